"""Procedural street world of one episode: street layout, static objects, traffic, the drive and the light.

World frame: x along the main street, y left, z up, metres; the road surface is the plane z = 0. The main
street runs along x; side streets cross it along y at junctions. Everything solid is an axis-aligned box or
a sphere (tree crowns), which is what :mod:`stereocalib.synth.raycast` intersects analytically. Two town
styles: town 1 (old town: two-lane street with parking, brick and plaster houses of 2-4 storeys, many trees,
dashed white centre line) and town 2 (modern: four lanes, double yellow centre line, concrete and glass
blocks of 3-12 storeys, few trees, tall street lights).

Every random number of an episode comes from ``rng(seed, episode, STREAM_WORLD)`` (see
:func:`stereocalib.synth.presets.rng`), so an episode is the same wherever and whenever it is built.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from stereocalib.synth.presets import STREAM_VARIETY, STREAM_WORLD, get_preset, rng

# Material ids (prim kinds for shading).
SKY, GROUND, SIDEWALK, BUILDING, TRUNK, FOLIAGE, POLE, LAMP, CAR_BODY, CAR_CABIN, WHEEL, PAINTED = range(12)
N_PARAM = 10  # per-box material parameters (buildings: see _building)
SIDEWALK_HEIGHT = 0.15
LOD_M = 100.0  # small objects farther than this from both cameras are left out of a frame


@dataclass(frozen=True)
class TownStyle:
    """Ranges of one town style (metres; colours are linear-RGB albedos)."""

    lanes: int
    lane_w: tuple[float, float]
    parking_prob: float
    sidewalk: tuple[float, float]
    block: tuple[float, float]
    floors: tuple[int, int]
    floor_h: tuple[float, float]
    width: tuple[float, float]
    depth: tuple[float, float]
    setback: tuple[float, float]
    facades: tuple[tuple[float, float, float], ...]
    facade_styles: tuple[int, ...]  # 0 brick, 1 plaster, 2 glass/concrete grid
    tree_spacing: tuple[float, float]
    crown: tuple[float, float]
    light_spacing: tuple[float, float]
    light_h: tuple[float, float]
    double_yellow: bool
    ground: tuple[float, float, float]
    open_lots: float = 0.0  # probability that a building plot stays empty (open land: the ground, trees, the sky)


TOWNS: dict[int, TownStyle] = {
    1: TownStyle(
        lanes=2,
        lane_w=(3.0, 3.6),
        parking_prob=0.85,
        sidewalk=(2.5, 4.0),
        block=(45.0, 75.0),
        floors=(2, 4),
        floor_h=(3.0, 3.5),
        width=(6.0, 15.0),
        depth=(9.0, 15.0),
        setback=(0.0, 1.5),
        facades=(
            (0.42, 0.16, 0.09),
            (0.50, 0.24, 0.13),
            (0.62, 0.52, 0.36),
            (0.70, 0.62, 0.46),
            (0.55, 0.33, 0.22),
            (0.66, 0.58, 0.52),
            (0.36, 0.20, 0.14),
        ),
        facade_styles=(0, 0, 1),
        tree_spacing=(8.0, 14.0),
        crown=(1.6, 2.6),
        light_spacing=(22.0, 32.0),
        light_h=(4.5, 6.0),
        double_yellow=False,
        ground=(0.20, 0.30, 0.10),
    ),
    2: TownStyle(
        lanes=4,
        lane_w=(3.2, 3.7),
        parking_prob=0.3,
        sidewalk=(3.0, 5.0),
        block=(60.0, 100.0),
        floors=(3, 12),
        floor_h=(3.3, 4.0),
        width=(12.0, 28.0),
        depth=(12.0, 22.0),
        setback=(0.5, 4.0),
        facades=(
            (0.55, 0.56, 0.58),
            (0.70, 0.70, 0.68),
            (0.38, 0.42, 0.48),
            (0.62, 0.58, 0.50),
            (0.80, 0.80, 0.78),
            (0.30, 0.33, 0.36),
        ),
        facade_styles=(2, 2, 1),
        tree_spacing=(18.0, 30.0),
        crown=(1.1, 1.8),
        light_spacing=(28.0, 40.0),
        light_h=(7.5, 9.5),
        double_yellow=True,
        ground=(0.28, 0.27, 0.24),
    ),
}


@dataclass
class Layout:
    """Street geometry the ground texture needs: main street |y| <= road_half, side streets at junction_x."""

    road_half: float
    lane_w: float
    lanes: int
    parking: float
    sidewalk: float
    junction_x: np.ndarray
    cross_half: float
    cross_len: np.ndarray
    double_yellow: bool
    x_range: tuple[float, float]


@dataclass
class Prims:
    """Solid primitives: boxes (N, 6) = (xmin, ymin, zmin, xmax, ymax, zmax) and spheres (M, 4) = (c, r)."""

    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    box_mat: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    box_color: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    box_param: np.ndarray = field(default_factory=lambda: np.zeros((0, N_PARAM)))
    spheres: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    sphere_color: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def concat(self, other: Prims) -> Prims:
        return Prims(*(np.concatenate([a, b]) for a, b in zip(self._fields(), other._fields())))

    def _fields(self) -> tuple[np.ndarray, ...]:
        return (self.boxes, self.box_mat, self.box_color, self.box_param, self.spheres, self.sphere_color)

    def select(self, keep_boxes: np.ndarray, keep_spheres: np.ndarray) -> Prims:
        b, s = keep_boxes, keep_spheres
        return Prims(
            self.boxes[b], self.box_mat[b], self.box_color[b], self.box_param[b], self.spheres[s], self.sphere_color[s]
        )

    def near(self, points: np.ndarray, small_m: float) -> Prims:
        """Level of detail: drop small objects (all but buildings and sidewalks) farther than ``small_m`` from
        every one of ``points`` (K, 3); at that range they are below a pixel and mostly lost in the haze."""
        lo, hi = self.boxes[:, None, :3], self.boxes[:, None, 3:]
        gap = np.linalg.norm(np.maximum(np.maximum(lo - points[None], points[None] - hi), 0.0), axis=-1)
        big = (self.box_mat == BUILDING) | (self.box_mat == SIDEWALK)
        keep_b = big | (gap.min(1) < small_m)
        dist = np.linalg.norm(self.spheres[:, None, :3] - points[None], axis=-1) - self.spheres[:, None, 3]
        return self.select(keep_b, dist.min(1) < small_m)

    def without_points(self, points: np.ndarray, margin: float) -> Prims:
        """Drop every primitive that contains one of ``points`` (K, 3) or comes within ``margin`` of it."""
        p = points[None, :, :]
        inside = ((self.boxes[:, None, :3] - margin <= p) & (p <= self.boxes[:, None, 3:] + margin)).all(-1)
        keep_b = ~inside.any(1)
        dist = np.linalg.norm(self.spheres[:, None, :3] - p, axis=-1)
        keep_s = ~(dist <= self.spheres[:, None, 3] + margin).any(1)
        return self.select(keep_b, keep_s)


class _Builder:
    """Accumulates primitives as Python lists, then packs them into :class:`Prims`."""

    def __init__(self) -> None:
        self.boxes: list = []
        self.mats: list = []
        self.colors: list = []
        self.params: list = []
        self.spheres: list = []
        self.sphere_colors: list = []

    def box(self, lo, hi, mat: int, color, param=None) -> None:
        self.boxes.append((*lo, *hi))
        self.mats.append(mat)
        self.colors.append(color)
        self.params.append(param if param is not None else (0.0,) * N_PARAM)

    def sphere(self, c, r: float, color) -> None:
        self.spheres.append((*c, r))
        self.sphere_colors.append(color)

    def car(self, cx: float, cy: float, along_x: bool, length: float, width: float, color) -> None:
        """A car as four boxes (body, cabin with windows, front and rear wheel pairs), centred at (cx, cy)."""

        def put(a0, a1, b_half, z0, z1, mat, col):
            if along_x:
                self.box((cx + a0, cy - b_half, z0), (cx + a1, cy + b_half, z1), mat, col)
            else:
                self.box((cx - b_half, cy + a0, z0), (cx + b_half, cy + a1, z1), mat, col)

        h = length / 2
        put(-h, h, width / 2, 0.3, 0.95, CAR_BODY, color)
        put(-0.32 * length, 0.18 * length, width / 2 - 0.08, 0.95, 1.45, CAR_CABIN, color)
        for a in (-0.32 * length, 0.30 * length):
            put(a - 0.31, a + 0.31, width / 2 + 0.02, 0.0, 0.62, WHEEL, (0.03, 0.03, 0.03))

    def prims(self) -> Prims:
        f = lambda x, w: np.asarray(x, np.float64).reshape(-1, w)  # noqa: E731
        return Prims(
            f(self.boxes, 6),
            np.asarray(self.mats, np.int64),
            f(self.colors, 3),
            f(self.params, N_PARAM),
            f(self.spheres, 4),
            f(self.sphere_colors, 3),
        )


@dataclass
class Environment:
    """Light of an episode: unit sun direction (towards the sun), colours (linear RGB), haze distance [m]."""

    sun_dir: np.ndarray
    sun_rgb: np.ndarray
    ambient_rgb: np.ndarray
    zenith_rgb: np.ndarray
    horizon_rgb: np.ndarray
    haze_m: float
    clouds: float


@dataclass
class Path:
    """The drive: straight along the main street in lane y_lane from x = 0, optionally turning at s = s_turn
    into a side street on a quarter circle of radius R (side +1 left, -1 right). s is the arc length [m]."""

    y_lane: float
    s_turn: float
    R: float
    side: int

    def pose(self, s: float) -> tuple[float, float, float]:
        """(x, y, heading) of the vehicle at arc length s; heading [rad] about z from the x axis."""
        if s <= self.s_turn:
            return s, self.y_lane, 0.0
        phi = min((s - self.s_turn) / self.R, math.pi / 2)
        x = self.s_turn + self.R * math.sin(phi)
        y = self.y_lane + self.side * self.R * (1 - math.cos(phi))
        rest = max(s - self.s_turn - self.R * math.pi / 2, 0.0)
        return x, y + self.side * rest, self.side * phi


@dataclass
class Traffic:
    """Moving cars on the main street: x(s) = x0 + speed * s (s = the drive's arc length), lane y."""

    x0: np.ndarray
    y: np.ndarray
    speed: np.ndarray
    length: np.ndarray
    color: np.ndarray

    def at(self, s: float, ego_xy: tuple[float, float], lane_w: float) -> Prims:
        b = _Builder()
        for x0, y, v, length, color in zip(self.x0, self.y, self.speed, self.length, self.color):
            x = x0 + v * s
            if abs(y - ego_xy[1]) < lane_w and -9.0 < x - ego_xy[0] < 11.0:
                continue  # never drive into the ego vehicle
            b.car(x, y, True, length, 1.8, tuple(color))
        return b.prims()


@dataclass
class Episode:
    """Everything episode-level: town, layout, static primitives, traffic, drive, frame positions, light."""

    town: int
    style: TownStyle  # the town's style, varied for presets with variety > 0
    layout: Layout
    static: Prims
    traffic: Traffic
    path: Path
    frame_s: np.ndarray
    env: Environment


def _frontage(
    b: _Builder,
    g: np.random.Generator,
    st: TownStyle,
    along_x: bool,
    line: float,
    side: int,
    a0: float,
    a1: float,
    across: float = 0.0,
) -> None:
    """Fill [a0, a1] along a street with buildings whose fronts stand ``line`` (+ setback) from its axis.

    Main street (along_x): the axis is y = 0 and ``side`` picks y > 0 or y < 0. Side street (not along_x): the
    axis is x = ``across``; buildings face it along y.
    """
    a = a0
    while a < a1 - 4.0:
        if st.open_lots and g.random() < st.open_lots:  # no draw at all for the towns without open land
            a += g.uniform(*st.width)
            continue
        w = min(g.uniform(*st.width), a1 - a)
        floors = int(g.integers(st.floors[0], st.floors[1] + 1))
        fh = g.uniform(*st.floor_h)
        h = floors * fh + g.uniform(0.3, 1.2)
        front = line + g.uniform(*st.setback)
        depth = g.uniform(*st.depth)
        style = int(g.choice(st.facade_styles))
        base = np.array(st.facades[int(g.integers(len(st.facades)))]) * g.uniform(0.85, 1.15, 3)
        glass = (0.04, 0.06, 0.08) if style == 2 else (0.025, 0.03, 0.04)
        win = g.uniform(0.35, 0.55) if style != 2 else g.uniform(0.6, 0.85)
        param = (
            style,
            fh,
            g.uniform(2.4, 3.6),
            win,
            g.uniform(0.45, 0.6),
            float(g.random() < 0.4),
            *np.array(glass) * g.uniform(0.7, 1.6),
            a + g.uniform(0.25, 0.75) * w,
        )
        near, far = front, front + depth
        lo_n, hi_n = (near, far) if side > 0 else (-far, -near)
        if along_x:
            b.box((a, lo_n, 0.0), (a + w, hi_n, h), BUILDING, tuple(np.clip(base, 0, 1)), param)
        else:
            b.box((across + lo_n, a, 0.0), (across + hi_n, a + w, h), BUILDING, tuple(np.clip(base, 0, 1)), param)
        a += w + (g.uniform(1.0, 5.0) if g.random() < 0.2 else 0.0)


def _street_furniture(
    b: _Builder,
    g: np.random.Generator,
    st: TownStyle,
    along_x: bool,
    kerb: float,
    sidewalk: float,
    a0: float,
    a1: float,
    across: float,
    blocked,
) -> None:
    """Trees and street lights on both sidewalks of a street segment [a0, a1] (kerb = road half-width)."""

    def put(a, off, lo_size, hi_size, z0, z1, mat, color):
        if along_x:
            b.box((a - lo_size, off - hi_size, z0), (a + lo_size, off + hi_size, z1), mat, color)
        else:
            b.box((across + off - hi_size, a - lo_size, z0), (across + off + hi_size, a + lo_size, z1), mat, color)

    for side in (1, -1):
        a = a0 + g.uniform(0, st.tree_spacing[1]) if math.isfinite(st.tree_spacing[1]) else a1  # inf: no trees
        while a < a1:
            if not blocked(a):
                off = side * (kerb + sidewalk * g.uniform(0.45, 0.7))
                trunk = g.uniform(2.2, 3.4)
                put(a, off, 0.14, 0.14, 0.0, trunk, TRUNK, (0.16, 0.10, 0.06))
                r = g.uniform(*st.crown)
                leaf = np.array((0.10, 0.22, 0.05)) * g.uniform(0.7, 1.3, 3)
                c = (a, off, trunk + 0.7 * r) if along_x else (across + off, a, trunk + 0.7 * r)
                b.sphere(c, r, tuple(leaf))
                for _ in range(2):
                    d = g.uniform(-0.6, 0.6, 3) * r
                    c2 = (c[0] + d[0], c[1] + d[1], c[2] + 0.5 * d[2])
                    b.sphere(c2, r * g.uniform(0.55, 0.8), tuple(leaf * g.uniform(0.8, 1.2)))
            a += g.uniform(*st.tree_spacing)
        a = a0 + g.uniform(0, st.light_spacing[0])
        while a < a1:
            if not blocked(a):
                off = side * (kerb + 0.45)
                h = g.uniform(*st.light_h)
                arm = g.uniform(1.2, 2.4)
                put(a, off, 0.09, 0.09, 0.0, h, POLE, (0.25, 0.26, 0.27))
                mid = off - side * arm / 2
                put(a, mid, 0.06, arm / 2, h - 0.12, h, POLE, (0.25, 0.26, 0.27))
                put(a, off - side * arm, 0.25, 0.16, h - 0.3, h - 0.1, LAMP, (0.9, 0.9, 0.8))
            a += g.uniform(*st.light_spacing)


def _environment(g: np.random.Generator) -> Environment:
    elev = math.radians(g.uniform(8.0, 65.0))
    azim = g.uniform(0, 2 * math.pi)
    sun_dir = np.array([math.cos(elev) * math.cos(azim), math.cos(elev) * math.sin(azim), math.sin(elev)])
    warm = np.clip((math.degrees(elev) - 5.0) / 35.0, 0.0, 1.0)
    overcast = g.uniform(0.0, 0.7) if g.random() < 0.5 else 0.0
    sun = np.array([1.0, 0.72, 0.5]) * (1 - warm) + np.array([1.0, 0.95, 0.88]) * warm
    sun = sun * g.uniform(2.2, 3.0) * (1 - overcast)
    zenith = np.array([0.16, 0.32, 0.72]) * (1 - overcast) + np.array([0.55, 0.57, 0.6]) * overcast
    horizon = np.array([0.72, 0.78, 0.85]) * (0.85 + 0.15 * warm) + np.array([0.08, 0.03, -0.05]) * (1 - warm)
    ambient = np.array([0.32, 0.40, 0.55]) * (1 - overcast) + np.array([0.6, 0.6, 0.6]) * overcast
    return Environment(
        sun_dir=sun_dir,
        sun_rgb=sun,
        ambient_rgb=ambient * g.uniform(0.75, 1.1),
        zenith_rgb=zenith * g.uniform(0.85, 1.15),
        horizon_rgb=np.clip(horizon, 0, 1),
        haze_m=g.uniform(150.0, 500.0),
        clouds=g.uniform(0.0, 0.8),
    )


def varied_style(st: TownStyle, g: np.random.Generator, v: float) -> TownStyle:
    """A random variation of a town style (domain randomisation); ``v`` in [0, 1] scales how far it strays: range
    scales by factors up to the bounds below (log-uniform), colours mixed with random ones, lane count and centre
    line re-drawn with probability v, and in 40 % of the towns open land (up to 95 % of the building plots left
    empty, as on suburban and country roads). v = 0 returns ``st`` itself and draws nothing."""
    if v <= 0:
        return st

    def factor(lo: float, hi: float) -> float:
        return math.exp(v * g.uniform(math.log(lo), math.log(hi)))

    def scaled(r: tuple[float, float], lo: float, hi: float) -> tuple[float, float]:
        f = factor(lo, hi)
        return (r[0] * f, r[1] * f)

    def colour(c) -> tuple[float, float, float]:
        w = v * g.uniform(0.3, 1.0)
        return tuple(np.clip((1 - w) * np.asarray(c) + w * g.uniform(0.04, 0.8, 3), 0.0, 1.0))

    f = factor(0.5, 2.5)
    lo = max(1, round(st.floors[0] * f))
    palette = [st.facades[int(g.integers(len(st.facades)))] for _ in range(6)]
    return dataclasses.replace(
        st,
        lanes=int(g.choice([2, 4])) if g.random() < v else st.lanes,
        lane_w=scaled(st.lane_w, 0.85, 1.15),
        parking_prob=float(np.clip(st.parking_prob + v * g.uniform(-0.7, 0.3), 0.0, 1.0)),
        sidewalk=scaled(st.sidewalk, 0.5, 1.6),
        block=scaled(st.block, 0.6, 1.8),
        floors=(lo, max(lo, round(st.floors[1] * f))),
        floor_h=scaled(st.floor_h, 0.9, 1.2),
        width=scaled(st.width, 0.6, 1.8),
        setback=(st.setback[0], st.setback[1] + v * g.uniform(0.0, 4.0)),
        facades=tuple(colour(c) for c in palette),
        facade_styles=(0, 1, 2) if g.random() < v else st.facade_styles,
        tree_spacing=scaled(st.tree_spacing, 0.4, 4.0),
        crown=scaled(st.crown, 0.7, 1.4),
        light_spacing=scaled(st.light_spacing, 0.6, 2.0),
        light_h=scaled(st.light_h, 0.8, 1.4),
        double_yellow=bool(g.random() < 0.5) if g.random() < v else st.double_yellow,
        ground=colour(st.ground),
        open_lots=v * g.uniform(0.3, 0.95) if g.random() < 0.4 else 0.0,
    )


def varied_environment(env: Environment, g: np.random.Generator, v: float) -> Environment:
    """The light of an episode varied as :func:`varied_style` varies its town: haze from a few tens of metres to
    clear air (0.35-3 times the town's), tinted and brighter or darker ambient light and sun, more or fewer clouds."""
    if v <= 0:
        return env
    tint = np.exp(v * g.uniform(-0.15, 0.15, 3))
    return dataclasses.replace(
        env,
        sun_rgb=env.sun_rgb * math.exp(v * g.uniform(-0.7, 0.3)),
        ambient_rgb=env.ambient_rgb * tint * math.exp(v * g.uniform(-0.4, 0.4)),
        haze_m=env.haze_m * math.exp(v * g.uniform(math.log(0.35), math.log(3.0))),
        clouds=float(np.clip(env.clouds + v * g.uniform(-0.3, 0.4), 0.0, 1.0)),
    )


def plain_style(st: TownStyle) -> TownStyle:
    """A town style stripped of clutter, for the ablation of the renderer's difficulty: no trees, no parked cars,
    plaster facades only (road, lane lines, kerbs, buildings with windows, street lights and traffic stay)."""
    return dataclasses.replace(st, tree_spacing=(math.inf, math.inf), parking_prob=0.0, facade_styles=(1,))


def plain_environment(env: Environment) -> Environment:
    """Light without haze or clouds (see :func:`plain_style`)."""
    return dataclasses.replace(env, haze_m=1e6, clouds=0.0)


def build_episode(preset_name: str, seed: int, episode: int) -> Episode:
    """Build episode ``episode`` of ``seed`` (cached per process; deterministic)."""
    return _build_episode(preset_name, int(seed), int(episode))


@lru_cache(maxsize=8)
def _build_episode(preset_name: str, seed: int, episode: int) -> Episode:
    preset = get_preset(preset_name)
    town = preset.town_of(episode)
    variety = rng(seed, episode, STREAM_VARIETY)  # its own stream: presets without variety draw the same worlds
    st = varied_style(TOWNS[town], variety, preset.variety)
    st = plain_style(st) if preset.plain else st
    g = rng(seed, episode, STREAM_WORLD)
    lane_w = g.uniform(*st.lane_w)
    parking = 2.3 if g.random() < st.parking_prob else 0.0
    road_half = st.lanes * lane_w / 2 + parking
    sidewalk = g.uniform(*st.sidewalk)
    cross_half = lane_w + g.uniform(0.0, 1.0)
    step = g.uniform(*preset.frame_step_m)
    drive_len = step * preset.frames_per_episode
    back, ahead = 260.0, min(preset.far_m, 330.0)
    x_lo, x_hi = -back, drive_len + ahead

    junctions = [x_lo + g.uniform(0, st.block[1])]
    while junctions[-1] < x_hi:
        junctions.append(junctions[-1] + g.uniform(*st.block))
    jx = np.array(junctions)
    cross_len = np.full(len(jx), 70.0)

    # The drive: our lane (right-hand traffic, y < 0), maybe a turn at a junction part-way along.
    lane = int(g.integers(st.lanes // 2))
    y_lane = -(lane + 0.5) * lane_w
    s_turn, radius, side = math.inf, 8.0, 1
    if g.random() < preset.turn_probability:
        target = g.uniform(0.25, 0.7) * drive_len
        cand = np.flatnonzero(jx > 20.0)
        j = int(cand[np.argmin(np.abs(jx[cand] - target))])
        side = 1 if g.random() < 0.5 else -1
        radius = g.uniform(6.0, 10.0) if side > 0 else g.uniform(3.5, 5.5)
        s_turn = jx[j] + side * lane_w / 2 - radius
        cross_len[j] = drive_len + back + 60.0
    path = Path(y_lane=y_lane, s_turn=s_turn, R=radius, side=side)
    frame_s = step * np.arange(preset.frames_per_episode) + g.uniform(-0.3, 0.3, preset.frames_per_episode) * step
    if preset.center_turn and math.isfinite(s_turn):
        frame_s += max(0.0, s_turn + radius * math.pi / 4 - float(np.mean(frame_s)))

    b = _Builder()
    kerb_color = np.array((0.52, 0.51, 0.49)) * g.uniform(0.85, 1.1)
    edge = cross_half + sidewalk  # junction half-extent along x, kerb to kerb incl. sidewalks

    def near_junction(x: float, pad: float = 0.0) -> bool:
        return bool(np.any(np.abs(jx - x) < edge + pad))

    line = road_half + sidewalk
    lots = np.concatenate([[x_lo], np.repeat(jx, 2) + np.tile([-edge, edge], len(jx)), [x_hi]]).reshape(-1, 2)
    for a0, a1 in lots:
        if a1 - a0 < 1.0:
            continue
        for s in (1, -1):
            y0, y1 = (road_half, line) if s > 0 else (-line, -road_half)
            b.box((a0, y0, 0.0), (a1, y1, SIDEWALK_HEIGHT), SIDEWALK, tuple(kerb_color))
            _frontage(b, g, st, True, line, s, a0 + 0.5, a1 - 0.5)
        _street_furniture(b, g, st, True, road_half, sidewalk, a0 + 1.0, a1 - 1.0, 0.0, lambda a: near_junction(a, 1.0))
    # Side streets: sidewalks and buildings beyond the main street's building rows.
    for xj, length in zip(jx, cross_len):
        for sy in (1, -1):
            y0, y1 = (road_half, length) if sy > 0 else (-length, -road_half)
            for sx in (1, -1):
                x0, x1 = (xj + cross_half, xj + edge) if sx > 0 else (xj - edge, xj - cross_half)
                b.box((x0, y0, 0.0), (x1, y1, SIDEWALK_HEIGHT), SIDEWALK, tuple(kerb_color))
                start = line + st.depth[1] + st.setback[1] + 2.0
                a0, a1 = (start, length) if sy > 0 else (-length, -start)
                _frontage(b, g, st, False, edge, sx, a0, a1, across=xj)
            a0, a1 = (line + 1.0, length) if sy > 0 else (-length, -line - 1.0)
            _street_furniture(b, g, st, False, cross_half, sidewalk, a0, a1, xj, lambda a: False)

    # Parked cars along the kerbs (not at junctions), and moving traffic on the main street.
    if parking:
        for s in (1, -1):
            x = x_lo + g.uniform(0, 6)
            while x < x_hi:
                if not near_junction(x, 6.0) and g.random() < 0.6:
                    b.car(x, s * (road_half - parking / 2), True, g.uniform(4.0, 4.8), 1.8, _car_color(g))
                x += g.uniform(5.8, 7.5)
    n = int(g.integers(4, 12))
    lanes_y = (np.arange(st.lanes) - st.lanes / 2 + 0.5) * lane_w
    ys = g.choice(lanes_y, n)
    traffic = Traffic(
        x0=g.uniform(-60.0, drive_len + 120.0, n),
        y=ys,
        speed=np.where(ys < 0, g.uniform(0.4, 1.1, n), -g.uniform(0.6, 1.3, n)),
        length=g.uniform(4.0, 4.9, n),
        color=np.array([_car_color(g) for _ in range(n)]),
    )
    layout = Layout(
        road_half=road_half,
        lane_w=lane_w,
        lanes=st.lanes,
        parking=parking,
        sidewalk=sidewalk,
        junction_x=jx,
        cross_half=cross_half,
        cross_len=cross_len,
        double_yellow=st.double_yellow,
        x_range=(x_lo, x_hi),
    )
    env = varied_environment(_environment(g), variety, preset.variety)
    env = plain_environment(env) if preset.plain else env
    return Episode(
        town=town, style=st, layout=layout, static=b.prims(), traffic=traffic, path=path, frame_s=frame_s, env=env
    )


def _car_color(g: np.random.Generator) -> tuple[float, float, float]:
    palette = (
        (0.6, 0.6, 0.62),
        (0.03, 0.03, 0.035),
        (0.75, 0.75, 0.76),
        (0.45, 0.04, 0.03),
        (0.05, 0.10, 0.32),
        (0.25, 0.26, 0.28),
        (0.8, 0.7, 0.2),
        (0.1, 0.25, 0.12),
    )
    c = np.array(palette[int(g.integers(len(palette)))]) * g.uniform(0.85, 1.1)
    return tuple(np.clip(c, 0.0, 1.0))


def frame_prims(ep: Episode, frame: int, camera_centres: np.ndarray) -> Prims:
    """All primitives of one frame (static + traffic), minus any that would contain a camera centre."""
    s = float(ep.frame_s[frame])
    x, y, _ = ep.path.pose(s)
    prims = ep.static.concat(ep.traffic.at(s, (x, y), ep.layout.lane_w))
    return prims.without_points(camera_centres, margin=0.03).near(camera_centres, LOD_M)
