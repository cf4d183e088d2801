"""Rig presets of the synthetic engine: every sampled range lives here, in one documented place.

A preset says how a rig is drawn per episode and how the frames of an episode are laid out along a drive.
Ranges are (low, high) and sampled uniformly; angles are given in degrees here (configuration, an edge of
the code) and stored in radians in every :class:`~stereocalib.StereoRig`.

``driving`` (the default): a rectified pair on a vehicle, labels in the semantics of docs/design.md section 1.
    HFoV 40-120 deg, fy/fx 0.98-1.02, principal point within +-3 % of the image centre ((W-1)/2, (H-1)/2),
    baseline 0.1-0.8 m, left camera at tx 0-2.5 m, ty +-0.5 m, tz 1.0-2.5 m in the vehicle frame (origin on
    the road, z up), pitch -8..+15 deg (positive looks down), yaw +-5 deg, roll +-3 deg. One rig per episode.

``cvgl``: the paper's CVGL structure, 2 towns x 25 rig configurations at 112x112, CVGL label semantics.
    The left camera is fixed on the vehicle (the authors' CARLA 0.8 mount X = 2, Y = 0, Z = 1.4, pitch -15
    deg, i.e. 15 deg down); each configuration offsets the right camera from it. Labels (CVGL semantics):
    fx = fy = W / (2 tan(FoV/2)) with FoV 50-150 deg (fx 15-120 px at W = 112), u0 = v0 = W/2,
    baseline = tx = the right camera's forward offset x in [-168, 0) m, ty = its CARLA-axis lateral offset
    (CARLA y points right) in [-5, 5] m, tz = its vertical offset in [-1.6, 0.4] m, pitch = its CARLA pitch
    offset (positive looks up) in [-45, 15] deg, stored in radians; yaw = roll = 0 (not varied). The right
    camera keeps the left camera's intrinsics. CARLA 0.8 measures the mount from the car's origin, which we
    put ``mount_origin_height`` = 0.4 m above the road, so the left camera is 1.8 m up and every right camera
    (1.8 + tz >= 0.2 m) stays above the road. Configuration c of a seed is the same for every episode
    c, c + 50, c + 100, ... (episodes beyond 50 are new drives with the same 50 rigs, as in the paper's
    123k pairs); configurations 0-24 are town 1, 25-49 town 2.

``raw`` and ``raw-fisheye``: raw rigs (never rectified) on the drives of ``drive``, 752x480 (a WVGA machine-vision
    sensor). Each camera has its own lens (:class:`RawLenses`): fx from a nominal HFoV, the right camera's fx
    within +-3 % of the left's, fy/fx 0.99-1.01, principal point within +-3 % of the centre. ``raw``: radial-
    tangential (OpenCV k1 k2 p1 p2), HFoV 60-90 deg as 2 atan(W / 2 fx), k1 -0.4..0.1, k2 -0.02..0.2, p1, p2
    +-0.002 (EuRoC's MT9V034 lenses: k1 -0.28, k2 0.07, p 2e-4; KITTI's: k1 -0.37, k2 0.2, p 1e-3).
    ``raw-fisheye``: equidistant (OpenCV fisheye k1..k4), HFoV 100-140 deg as W / fx (r = f theta), k1 +-0.05,
    k2 +-0.03, k3 +-0.01, k4 +-0.005. A lens whose distortion folds within 1.1 times the image corners' radius
    (not one-to-one over the image) is drawn again. The right camera is turned against the left by up to
    +-3 deg about each axis and sits at the baseline (0.1-0.8 m to the left) plus +-2 cm forward and +-2 cm up.
    Labels: the camera JSON holds the left lens's fx, fy, u0, v0, baseline = the distance between the optical
    centres, and the left camera's mount; the truth of the pair is the :class:`~stereocalib.core.lens.RawRig`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from stereocalib.core.camera import OPTICAL_FROM_CAMERA, StereoRig
from stereocalib.core.lens import Lens, RawRig
from stereocalib.errors import StereocalibError

Range = tuple[float, float]

# Seed-stream tags: every random number derives from (seed, episode[, frame], tag) through these.
STREAM_RIG, STREAM_WORLD, STREAM_DRIVE, STREAM_FRAME, STREAM_SENSOR, STREAM_VARIETY = 11, 12, 13, 14, 15, 16


@dataclass(frozen=True)
class RawLenses:
    """How the two cameras of a raw rig are drawn (every camera its own lens; ranges uniform, module docstring).

    ``model`` is "radtan" or "fisheye"; the preset's ``hfov_deg`` gives the left camera's nominal fx (radtan:
    W / (2 tan(hfov / 2)); fisheye: W / hfov, equidistant). ``coefficients`` are the ranges of the four
    distortion coefficients in OpenCV's D order (radtan k1 k2 p1 p2, fisheye k1 k2 k3 k4). ``rotation_deg``
    bounds the right camera's rotation relative to the left about each camera axis; ``forward_m`` and
    ``up_m`` its offset beside the baseline, along the left camera's x_cam and z_cam."""

    model: str
    focal_spread: float  # the right camera's fx = the left's times 1 + U(-spread, spread)
    fy_over_fx: Range
    principal_offset: float  # fraction of W and H from the image centre, per camera
    coefficients: tuple[Range, Range, Range, Range]
    rotation_deg: float
    forward_m: Range
    up_m: Range


#: A lens is drawn again when its distortion folds within this many times the image corners' normalised radius.
FOLD_MARGIN = 1.1
#: Draws of a lens before the ranges count as impossible (a programming error of the preset).
LENS_DRAWS = 100


@dataclass(frozen=True)
class Preset:
    """One preset: default image size (W, H), episode layout and the rig ranges (degrees, metres).

    ``configs`` = 0 draws a fresh rig per episode; ``configs`` = n cycles n fixed rig configurations
    (episode e uses configuration e % n). ``towns`` are the town styles; with configurations, configuration c
    belongs to town ``towns[c * len(towns) // configs]``, otherwise episode e is town ``towns[e % len(towns)]``.
    ``frame_step_m`` is the distance driven between frames, ``turn_probability`` the chance that an episode's
    drive turns into a side street (``center_turn``: the episode's frames are centred on that turn), ``far_m`` the
    longest ray (beyond it is sky, disparity 0).
    """

    name: str
    size: tuple[int, int]
    frames_per_episode: int
    towns: tuple[int, ...]
    rectified: bool
    configs: int
    hfov_deg: Range
    fy_over_fx: Range
    principal_offset: float
    baseline: Range
    tx: Range
    ty: Range
    tz: Range
    pitch_deg: Range
    yaw_deg: Range
    roll_deg: Range
    frame_step_m: Range
    turn_probability: float
    far_m: float
    mount: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # left camera x, y, z [m], pitch [deg]
    mount_origin_height: float = 0.0
    center_turn: bool = False  # the frames are shifted along the drive so that its turn falls mid-episode
    variety: float = 0.0  # domain randomisation of the town styles and the light, 0 (none) to 1 (world.varied_style)
    plain: bool = False  # no trees, parked cars, haze or clouds; plaster facades (world.plain_style)
    raw: RawLenses | None = None  # a raw rig (each camera its own lens and pose) instead of a rectified one

    def config_of(self, episode: int) -> int:
        """The rig configuration an episode uses (the episode itself when configurations are not fixed)."""
        return episode % self.configs if self.configs else episode

    def town_of(self, episode: int) -> int:
        """The town style (1 or 2) of an episode."""
        if self.configs:
            return self.towns[self.config_of(episode) * len(self.towns) // self.configs]
        return self.towns[episode % len(self.towns)]


PRESETS: dict[str, Preset] = {
    "driving": Preset(
        name="driving",
        size=(224, 112),
        frames_per_episode=12,
        towns=(1, 2),
        rectified=True,
        configs=0,
        hfov_deg=(40.0, 120.0),
        fy_over_fx=(0.98, 1.02),
        principal_offset=0.03,
        baseline=(0.1, 0.8),
        tx=(0.0, 2.5),
        ty=(-0.5, 0.5),
        tz=(1.0, 2.5),
        pitch_deg=(-8.0, 15.0),
        yaw_deg=(-5.0, 5.0),
        roll_deg=(-3.0, 3.0),
        frame_step_m=(3.0, 9.0),
        turn_probability=0.3,
        far_m=400.0,
    ),
    "cvgl": Preset(
        name="cvgl",
        size=(112, 112),
        frames_per_episode=60,
        towns=(1, 2),
        rectified=False,
        configs=50,
        hfov_deg=(2 * math.degrees(math.atan(56 / 120)), 2 * math.degrees(math.atan(56 / 15))),
        fy_over_fx=(1.0, 1.0),
        principal_offset=0.0,
        baseline=(-168.0, 0.0),
        tx=(-168.0, 0.0),
        ty=(-5.0, 5.0),
        tz=(-1.6, 0.4),
        pitch_deg=(-45.0, 15.0),
        yaw_deg=(0.0, 0.0),
        roll_deg=(0.0, 0.0),
        frame_step_m=(2.0, 4.0),
        turn_probability=0.3,
        far_m=600.0,
        mount=(2.0, 0.0, 1.4, -15.0),
        mount_origin_height=0.4,
    ),
}


# Drives for self-calibration (docs/design.md section 6): the driving rigs with square pixels, 24 close frames an
# episode (0.8-1.2 m apart, as a car at 30-40 km/h filmed at 10 Hz), centred on a turn into a side street.
PRESETS["drive"] = dataclasses.replace(
    PRESETS["driving"],
    name="drive",
    size=(640, 320),
    frames_per_episode=24,
    fy_over_fx=(1.0, 1.0),
    frame_step_m=(0.8, 1.2),
    turn_probability=1.0,
    center_turn=True,
)


# Domain randomisation (docs/design.md section 3.2): the driving rigs in streets and light that stray from the two
# town styles (layouts, densities, building sizes and colours, haze, sun), for networks that must meet real towns.
PRESETS["varied"] = dataclasses.replace(PRESETS["driving"], name="varied", variety=1.0)
# The renderer's difficulty, for the ablation: the driving rigs and drives in uncluttered streets under clear air.
PRESETS["plain"] = dataclasses.replace(PRESETS["driving"], name="plain", plain=True)
# The throwaway prototype's conditions, for the ablation's "is anything broken" cell: plain streets, a new rig for
# every pair (one frame an episode), and no yaw, roll or lateral offset (the other ranges as `driving`).
PRESETS["prototype"] = dataclasses.replace(
    PRESETS["plain"], name="prototype", frames_per_episode=1, ty=(0.0, 0.0), yaw_deg=(0.0, 0.0), roll_deg=(0.0, 0.0)
)


# Raw rigs (docs/design.md section 3.2): the drives of `drive`, each camera with its own lens and the right camera
# turned and offset, at the size of a WVGA machine-vision sensor (EuRoC's MT9V034).
PRESETS["raw"] = dataclasses.replace(
    PRESETS["drive"],
    name="raw",
    size=(752, 480),
    rectified=False,
    hfov_deg=(60.0, 90.0),
    raw=RawLenses(
        model="radtan",
        focal_spread=0.03,
        fy_over_fx=(0.99, 1.01),
        principal_offset=0.03,
        coefficients=((-0.4, 0.1), (-0.02, 0.2), (-0.002, 0.002), (-0.002, 0.002)),
        rotation_deg=3.0,
        forward_m=(-0.02, 0.02),
        up_m=(-0.02, 0.02),
    ),
)
PRESETS["raw-fisheye"] = dataclasses.replace(
    PRESETS["raw"],
    name="raw-fisheye",
    hfov_deg=(100.0, 140.0),
    raw=dataclasses.replace(
        PRESETS["raw"].raw,
        model="fisheye",
        coefficients=((-0.05, 0.05), (-0.03, 0.03), (-0.01, 0.01), (-0.005, 0.005)),
    ),
)


def get_preset(name: str) -> Preset:
    """The preset called ``name``; an unknown name raises :class:`StereocalibError` listing the valid ones."""
    try:
        return PRESETS[name]
    except KeyError:
        raise StereocalibError(f"unknown preset {name!r}: choose one of {', '.join(sorted(PRESETS))}") from None


def rng(seed: int, *keys: int) -> np.random.Generator:
    """A numpy generator seeded from (seed, *keys) only: no global state, same numbers on every machine."""
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, *(int(k) for k in keys)])


@dataclass(frozen=True)
class CameraPair:
    """What the renderer needs of a rig: each camera's lens and pose in the vehicle frame.

    ``left_R``/``right_R`` are vehicle-from-camera rotations (camera frame: x forward, y left, z up),
    ``left_t``/``right_t`` the camera centres in the vehicle frame (origin on the road, z up). ``rig`` holds
    the labels in the preset's semantics, at the same image size.
    """

    rig: StereoRig
    left_lens: Lens
    right_lens: Lens
    left_R: np.ndarray
    left_t: np.ndarray
    right_R: np.ndarray
    right_t: np.ndarray

    def raw_rig(self, width: int, height: int) -> RawRig:
        """The pair's exact calibration in OpenCV's convention: x_right = R x_left + T (optical frames, metres)."""
        M = OPTICAL_FROM_CAMERA
        R = M @ self.right_R.T @ self.left_R @ M.T
        T = M @ self.right_R.T @ (self.left_t - self.right_t)
        return RawRig(self.left_lens, self.right_lens, R, T, width, height)


def _uniform(g: np.random.Generator, r: Range) -> float:
    return float(r[0]) if r[0] == r[1] else float(g.uniform(r[0], r[1]))


def sample_rig(preset: Preset, seed: int, episode: int, size: tuple[int, int] | None = None) -> CameraPair:
    """Draw the rig of ``episode`` (seeded by (seed, configuration)) at image size (W, H)."""
    W, H = size or preset.size
    g = rng(seed, preset.config_of(episode), STREAM_RIG)
    hfov = math.radians(_uniform(g, preset.hfov_deg))
    if preset.raw is not None:
        return _sample_raw(preset, g, hfov, W, H)
    fx = W / (2.0 * math.tan(hfov / 2.0))
    fy = fx * _uniform(g, preset.fy_over_fx)
    if preset.rectified:
        u0 = (W - 1) / 2 + preset.principal_offset * W * g.uniform(-1.0, 1.0)
        v0 = (H - 1) / 2 + preset.principal_offset * H * g.uniform(-1.0, 1.0)
        baseline = _uniform(g, preset.baseline)
        tx, ty, tz = (_uniform(g, r) for r in (preset.tx, preset.ty, preset.tz))
        pitch, yaw, roll = (math.radians(_uniform(g, r)) for r in (preset.pitch_deg, preset.yaw_deg, preset.roll_deg))
        rig = StereoRig(
            fx=fx, fy=fy, u0=u0, v0=v0, baseline=baseline, tx=tx, ty=ty, tz=tz, pitch=pitch, yaw=yaw, roll=roll
        )
        R = rig.rotation()
        t = rig.translation()
        right_t = t + R @ np.array([0.0, -baseline, 0.0])
        lens = Lens("pinhole", fx, fy, u0, v0)
        return CameraPair(rig, lens, lens, R, t, R.copy(), right_t)
    # CVGL semantics: labels are the right camera's offsets from the fixed left mount (CARLA axes).
    u0 = v0 = W / 2
    dx, dy, dz = (_uniform(g, r) for r in (preset.tx, preset.ty, preset.tz))
    dpitch = _uniform(g, preset.pitch_deg)
    mx, my, mz, mpitch = preset.mount
    # CARLA: y right, positive pitch looks up; ours: y left, positive pitch looks down.
    left_t = np.array([mx, -my, mz + preset.mount_origin_height])
    left_pitch = -math.radians(mpitch)
    left_R = StereoRig(pitch=left_pitch, yaw=0.0, roll=0.0).rotation()
    right_t = left_t + np.array([dx, -dy, dz])
    right_R = StereoRig(pitch=left_pitch - math.radians(dpitch), yaw=0.0, roll=0.0).rotation()
    rig = StereoRig(
        fx=fx, fy=fy, u0=u0, v0=v0, baseline=dx, tx=dx, ty=dy, tz=dz, pitch=math.radians(dpitch), yaw=0.0, roll=0.0
    )
    lens = Lens("pinhole", fx, fy, u0, v0)
    return CameraPair(rig, lens, lens, left_R, left_t, right_R, right_t)


def _draw_lens(spec: RawLenses, g: np.random.Generator, fx: float, W: int, H: int) -> Lens:
    """One camera's lens around focal length ``fx`` [px], drawn again until it is one-to-one over the image."""
    corners_u, corners_v = np.array([-0.5, W - 0.5, -0.5, W - 0.5]), np.array([-0.5, -0.5, H - 0.5, H - 0.5])
    for _ in range(LENS_DRAWS):
        fy = fx * _uniform(g, spec.fy_over_fx)
        u0 = (W - 1) / 2 + spec.principal_offset * W * g.uniform(-1.0, 1.0)
        v0 = (H - 1) / 2 + spec.principal_offset * H * g.uniform(-1.0, 1.0)
        lens = Lens(spec.model, fx, fy, u0, v0, tuple(_uniform(g, r) for r in spec.coefficients))
        radius = np.hypot(*lens.normalized(corners_u, corners_v))
        if np.all(np.isfinite(radius)) and FOLD_MARGIN * radius.max() < lens.max_radius:
            return lens
    raise RuntimeError(f"no {spec.model} lens one-to-one over {W}x{H} in {LENS_DRAWS} draws: check the preset's ranges")


def _sample_raw(preset: Preset, g: np.random.Generator, hfov: float, W: int, H: int) -> CameraPair:
    """A raw rig: the mount as for ``driving``, each camera its own lens, the right camera turned and offset."""
    spec = preset.raw
    fx = W / hfov if spec.model == "fisheye" else W / (2.0 * math.tan(hfov / 2.0))
    left = _draw_lens(spec, g, fx, W, H)
    right = _draw_lens(spec, g, fx * (1.0 + spec.focal_spread * g.uniform(-1.0, 1.0)), W, H)
    baseline = _uniform(g, preset.baseline)
    tx, ty, tz = (_uniform(g, r) for r in (preset.tx, preset.ty, preset.tz))
    pitch, yaw, roll = (math.radians(_uniform(g, r)) for r in (preset.pitch_deg, preset.yaw_deg, preset.roll_deg))
    # The right camera in the left camera's frame: turned by Rz Ry Rx of small angles, centre beside the baseline.
    dpitch, dyaw, droll = (math.radians(spec.rotation_deg * g.uniform(-1.0, 1.0)) for _ in range(3))
    turn = StereoRig(pitch=dpitch, yaw=dyaw, roll=droll).rotation()
    centre = np.array([_uniform(g, spec.forward_m), -baseline, _uniform(g, spec.up_m)])
    mount = StereoRig(pitch=pitch, yaw=yaw, roll=roll)
    R, t = mount.rotation(), np.array([tx, ty, tz])
    rig = StereoRig(
        fx=left.fx,
        fy=left.fy,
        u0=left.u0,
        v0=left.v0,
        baseline=float(np.linalg.norm(centre)),
        tx=tx,
        ty=ty,
        tz=tz,
        pitch=pitch,
        yaw=yaw,
        roll=roll,
    )
    return CameraPair(rig, left, right, R, t, R @ turn, t + R @ centre)
