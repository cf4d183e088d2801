"""`refine`: improve a prior calibration (a network's prediction or a given one) with the pair's own geometry.

Rectified pair: SGBM disparity -> RANSAC ground plane -> pitch, roll, tz, fused with the prior by their
uncertainties; the plane fixes the ratio of height to baseline, so an uncertain prior baseline and height are
re-estimated jointly (:func:`fuse_scale`). Intrinsics, tx, ty and yaw are unobservable from the plane and
kept. Unrectified
pair: essential matrix -> the right camera's rotation and translation direction in the left camera's frame,
reported in ``diagnostics["right_camera"]``, to be trusted when ``diagnostics["essential"]["reliable"]``
(pitch, yaw, roll in rad; tx, ty, tz in m, scaled by the prior
baseline). Whenever the evidence is weak the prior is kept and a warning says why.

Not every rectified pair is a road view: a quick low-resolution look (:func:`scene_view`) classifies the scene first
(:func:`stereocalib.refine.ground.classify_scene`). A camera looking down at a plane that fills the view (a stereo
head over a table) gets its pitch, roll and height from that plane at any orientation, with a warning, instead of an
upright road fit that finds nothing or a spurious plane.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stereocalib.core.camera import StereoRig
from stereocalib.core.fusion import fuse, fuse_many
from stereocalib.core.params import GROUND_POSE, RIG_FIELDS, STEREO
from stereocalib.errors import StereocalibError
from stereocalib.refine.essential import estimate_relative_pose
from stereocalib.refine.ground import PLANE_FILLS_VIEW, SceneView, classify_scene, fit_ground, road_sigma
from stereocalib.refine.stereo import as_uint8, compute_disparity, max_disparity_from_rig

GROUND_PARAMS: tuple[str, ...] = GROUND_POSE
NEEDED: tuple[str, ...] = STEREO
#: Width (px) the scene is classified at (:func:`scene_view`): planes need no detail, and at this width the SGBM pass
#: and both plane fits took a median 87 ms on a KITTI pair (1241x376; the shared 2-core machine).
PROBE_WIDTH = 256
#: Largest disparity the scene probe searches, as a share of the image width, whatever the prior's baseline says:
#: a table 0.8 m below a 12 cm rig with a 65 deg field of view shows 0.10-0.13 W; 31 road pairs' 90th-percentile
#: disparities were 0.01-0.11 W.
PROBE_RANGE = 0.25
#: Percentile of the probe's disparities taken as the scene's largest, and the margin put on it for the
#: full-resolution search of a camera looking down (the prior's 3 m minimum depth is a road's, not a table's).
PROBE_TOP_PERCENTILE = 99.0
LOOKING_DOWN_RANGE_MARGIN = 1.25


@dataclass
class RefineResult:
    """Refined rig (the caller's resolution), 1-sigma per rig field (section-1 units, NaN where unknown),
    diagnostics (plain values: fit statistics, timings, the disparity proxy), warnings (one line each) and
    the dense disparity map used (px, NaN invalid; None for an unrectified pair)."""

    rig: StereoRig
    sigma: dict[str, float]
    diagnostics: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    disparity: np.ndarray | None = field(default=None, repr=False)


def disparity_proxy(disparity: np.ndarray, u_ref: float, v_ref: float, radius: int = 2) -> float:
    """The paper's proxy variable from real matching: median valid disparity (px) in the (2r+1)^2 patch
    centred on the reference pixel (u_ref, v_ref); NaN if the patch has no valid disparity."""
    H, W = disparity.shape
    u, v = int(round(u_ref)), int(round(v_ref))
    patch = disparity[max(0, v - radius) : min(H, v + radius + 1), max(0, u - radius) : min(W, u + radius + 1)]
    good = patch[np.isfinite(patch) & (patch > 0)]
    return float(np.median(good)) if good.size else math.nan


def _check_inputs(left, right, prior: StereoRig) -> tuple[np.ndarray, np.ndarray]:
    # The principal point may lie anywhere (a crop moves it outside the image); focal lengths and baseline are > 0.
    missing = [
        k for k in NEEDED if not (math.isfinite(getattr(prior, k)) and (k in ("u0", "v0") or getattr(prior, k) > 0))
    ]
    if missing:
        raise StereocalibError(
            f"refine needs a prior with finite {', '.join(missing)} (fx, fy and baseline > 0); pass a calibration "
            "or a network prediction that gives them"
        )
    left, right = as_uint8(left), as_uint8(right)
    if left.shape != right.shape:
        raise StereocalibError(
            f"left and right images differ in size ({left.shape[1]}x{left.shape[0]} vs "
            f"{right.shape[1]}x{right.shape[0]}); pass the two views of one pair"
        )
    return left, right


def prior_intrinsic_sigma(pitch: float, tz: float, prior: StereoRig, prior_sigma: dict[str, float]) -> dict[str, float]:
    """1-sigma that the prior's own v0, fy and baseline uncertainty adds to a ground fit's pitch (rad) and tz (m).

    The plane fixes the horizon row v_h in the image and the height in units of the baseline, so pitch =
    atan((v0 - v_h) / fy) moves by cos^2(p) dv0 / fy and -sin(p) cos(p) dfy / fy, and tz by tz * db / b. A
    missing or NaN sigma adds nothing (the ``geometric`` setting: intrinsics and baseline given exactly).
    """

    def given(name: str) -> float:
        s = float(prior_sigma.get(name, math.nan))
        return s if math.isfinite(s) else 0.0

    c, s = math.cos(pitch), math.sin(pitch)
    return {
        "pitch": math.hypot(c * c * given("v0"), s * c * given("fy")) / prior.fy,
        "tz": abs(tz) * given("baseline") / prior.baseline,
    }


def scene_view(left, right, prior: StereoRig, **options) -> tuple[SceneView, float]:
    """The kind of view a rectified pair shows, from a disparity map at :data:`PROBE_WIDTH` px searched up to
    :data:`PROBE_RANGE` of the width (:func:`stereocalib.refine.ground.classify_scene` with ``prior``'s
    intrinsics, baseline and upright pose; ``options``: keywords of ``fit_ground``), and the scene's largest
    disparity in the caller's pixels (the :data:`PROBE_TOP_PERCENTILE` percentile; NaN if nothing matched)."""
    import cv2

    left, right = as_uint8(left), as_uint8(right)
    H, W = left.shape[:2]
    scale = min(1.0, PROBE_WIDTH / W)
    size = (max(1, round(W * scale)), max(1, round(H * scale)))
    if scale < 1.0:
        left, right = (cv2.resize(x, size, interpolation=cv2.INTER_AREA) for x in (left, right))
    disparity = compute_disparity(left, right, max_disparity=PROBE_RANGE * size[0], upsample=False)
    view = classify_scene(disparity, prior.resized((W, H), size), **options)
    valid = disparity[np.isfinite(disparity)]
    largest = float(np.percentile(valid, PROBE_TOP_PERCENTILE)) * W / size[0] if valid.size else math.nan
    return view, largest


def _ground_report(ground, model: str) -> dict[str, Any]:
    return {
        "model": model,
        "reliable": ground.reliable,
        "reason": ground.reason,
        "pitch": ground.pitch,
        "roll": ground.roll,
        "tz": ground.tz,
        "inlier_ratio": ground.inlier_ratio,
        "road_support": ground.road_support,
        "residual_m": ground.residual,
        "residual_px": ground.residual_px,
        "n_points": ground.n_points,
        "n_inliers": ground.n_inliers,
        "sigma": dict(ground.sigma),
    }


def _refine_looking_down(left, right, prior, prior_sigma, ref, view, largest, min_depth, upsample, ground_options):
    """A camera looking down at a plane that fills the view: pitch, roll and tz of that plane at any orientation
    (full resolution, searched up to the probe's largest disparity), not fused with the prior, whose road-view pose
    says nothing here; the prior's intrinsic and baseline sigmas are added to the fit's. tz is at the prior's
    baseline. -> (pose values, sigmas, disparity map, diagnostics, warnings) as :func:`_refine_ground`."""
    t0 = time.perf_counter()
    search = max_disparity_from_rig(prior, min_depth)
    if math.isfinite(largest):
        search = max(search, LOOKING_DOWN_RANGE_MARGIN * largest)
    disparity = compute_disparity(left, right, max_disparity=search, upsample=upsample)
    t1 = time.perf_counter()
    options = {**(ground_options or {}), "upright": False, "max_height": math.inf}
    plane = fit_ground(disparity, prior, **options)
    diagnostics = _fit_diagnostics(disparity, plane, "dominant plane (camera looking down)", view, ref, t0, t1)
    prior_pose = {k: getattr(prior, k) for k in GROUND_PARAMS}
    kept = {k: prior_sigma.get(k, math.nan) for k in GROUND_PARAMS}
    head = f"the scene is not a forward road view: the camera looks down at a plane ({view.reason})"
    if not plane.reliable or plane.inlier_ratio < PLANE_FILLS_VIEW:
        why = plane.reason or f"it holds only {plane.inlier_ratio:.0%} of the view at full resolution"
        diagnostics["ground"]["reliable"] = False
        warning = f"{head}, but its fit failed ({why}); pitch, roll and tz kept from the prior"
        return prior_pose, kept, disparity, diagnostics, [warning]
    added = prior_intrinsic_sigma(plane.pitch, plane.tz, prior, prior_sigma)
    sigma = {k: math.hypot(s, added.get(k, 0.0)) for k, s in plane.sigma.items()}
    warning = (
        f"{head}: pitch {math.degrees(plane.pitch):.1f} deg, roll {math.degrees(plane.roll):.1f} deg and height "
        f"{plane.tz:.2f} m (at the prior's baseline of {prior.baseline:.3g} m) are that plane's, not a road's"
    )
    return plane.values(), sigma, disparity, diagnostics, [warning]


def _fit_diagnostics(disparity, plane, model: str, view, ref, t0: float, t1: float) -> dict[str, Any]:
    """The diagnostics of one plane fit: matching and fitting times [s] (started at t0, fit from t1), the valid
    disparity fraction, the fit (:func:`_ground_report` with its ``model`` name), the scene probe's facts and, with
    a reference pixel ``ref``, its disparity."""
    diagnostics: dict[str, Any] = dict(
        seconds_matching=t1 - t0,
        seconds_ground=time.perf_counter() - t1,
        valid_fraction=float(np.isfinite(disparity).mean()),
        ground=_ground_report(plane, model),
        scene=view.facts(),
    )
    if ref is not None:
        diagnostics["disparity"] = disparity_proxy(disparity, *ref)
    return diagnostics


def _refine_ground(
    left,
    right,
    prior: StereoRig,
    prior_sigma: dict[str, float],
    ref,
    min_depth: float,
    upsample: bool | None,
    ground_options: dict[str, Any] | None,
):
    """Scene probe, disparity, ground fit and fusion -> (pose values, sigmas, disparity map, diagnostics,
    warnings); a camera looking down goes to :func:`_refine_looking_down`."""
    view, largest = scene_view(left, right, prior)
    if view.kind == "looking down":
        return _refine_looking_down(
            left, right, prior, prior_sigma, ref, view, largest, min_depth, upsample, ground_options
        )
    t0 = time.perf_counter()
    disparity = compute_disparity(
        left, right, max_disparity=max_disparity_from_rig(prior, min_depth), upsample=upsample
    )
    t1 = time.perf_counter()
    ground = fit_ground(disparity, prior, **(ground_options or {}))
    diagnostics = _fit_diagnostics(disparity, ground, "upright ground plane", view, ref, t0, t1)
    prior_pose = {k: getattr(prior, k) for k in GROUND_PARAMS}
    if not ground.reliable:
        warning = f"ground-plane fit not used ({ground.reason}); pitch, roll and tz kept from the prior"
        return prior_pose, {k: prior_sigma.get(k, math.nan) for k in GROUND_PARAMS}, disparity, diagnostics, [warning]
    values, sigma, scale = fuse_ground(ground.values(), dict(ground.sigma), prior, prior_sigma)
    if scale is not None:
        diagnostics["scale"] = scale
    return values, road_sigma(sigma), disparity, diagnostics, []


def fuse_ground(
    ground: dict[str, float], ground_sigma: dict[str, float], prior: StereoRig, prior_sigma: dict[str, float]
) -> tuple[dict[str, float], dict[str, float], dict | None]:
    """A ground-plane pose (pitch, roll, tz with the fit's own 1-sigmas, which assume exact intrinsics and
    baseline) fused with the prior: adds what the prior's intrinsic uncertainty does to the fit, fuses by inverse
    variance and, through :func:`fuse_scale`, baseline and height. -> (values, sigmas, scale or None)."""
    fit_sigma_tz = ground_sigma["tz"]
    added = prior_intrinsic_sigma(ground["pitch"], ground["tz"], prior, prior_sigma)
    ground_sigma = {k: math.hypot(s, added.get(k, 0.0)) for k, s in ground_sigma.items()}
    prior_pose = {k: getattr(prior, k) for k in GROUND_PARAMS}
    values, sigma = fuse(prior_pose, prior_sigma, ground, ground_sigma)
    scale = fuse_scale(ground["tz"], fit_sigma_tz, prior, prior_sigma)
    if scale is not None:
        values.update(tz=scale["tz"], baseline=scale["baseline"])
        sigma.update(tz=scale["sigma_tz"], baseline=scale["sigma_baseline"])
    return values, sigma, scale


def refine_sequence(pairs, prior: StereoRig, prior_sigma: dict[str, float], min_depth: float = 3.0):
    """The ground plane of several rectified pairs of one rig, fused: each frame's fit (SGBM disparity, RANSAC
    plane) is independent, so the fits are averaged by inverse variance first and fused with the prior once.
    -> (values, sigmas, diagnostics {frames, reliable, per-frame reasons}, warnings)."""
    fits, sigmas, reasons = [], [], []
    for left, right in pairs:
        left, right = _check_inputs(left, right, prior)
        disparity = compute_disparity(left, right, max_disparity=max_disparity_from_rig(prior, min_depth))
        ground = fit_ground(disparity, prior)
        reasons.append(ground.reason)
        if ground.reliable:
            fits.append(ground.values())
            sigmas.append(dict(ground.sigma))
    diagnostics: dict[str, Any] = {"frames": len(reasons), "reliable": len(fits)}
    if not fits:
        values = {k: getattr(prior, k) for k in GROUND_PARAMS}
        warning = f"ground-plane fit not used in any of {len(reasons)} frames ({reasons[0] if reasons else 'none'})"
        return values, {k: prior_sigma.get(k, math.nan) for k in GROUND_PARAMS}, diagnostics, [warning]
    ground, ground_sigma = fuse_many(fits, sigmas)
    diagnostics["ground"] = {**ground, "sigma": ground_sigma}
    values, sigma, scale = fuse_ground(ground, ground_sigma, prior, prior_sigma)
    if scale is not None:
        diagnostics["scale"] = scale
    return values, road_sigma(sigma, len(fits)), diagnostics, []


def fuse_scale(tz_fit: float, sigma_fit: float, prior: StereoRig, prior_sigma: dict[str, float]) -> dict | None:
    """Joint estimate of baseline and height from an uncertain prior of both and the ground fit.

    Stereo geometry fixes only their ratio: the plane fitted with the prior baseline b0 lies tz_fit below the
    camera, so tz / baseline = tz_fit / b0 =: r (relative error sigma_fit / tz_fit). With the prior's own tz
    and baseline (log-normal, relative sigmas), log b is measured twice — by the prior baseline and by
    log tz_prior - log r — and fused by inverse variance; then tz combines the prior tz with r * b. This is how
    a good height prior corrects a poor baseline and vice versa; a known height (sigma 0) fixes the baseline up to
    the fit's own error. None when the baseline is known (sigma 0: the plane then gives the height directly) or
    either sigma is missing.
    """
    s_tz, s_b = (float(prior_sigma.get(k, math.nan)) for k in ("tz", "baseline"))
    if s_tz == 0.0 and math.isfinite(s_b) and s_b > 0 and prior.tz > 0 and tz_fit > 0:
        # A known height: the plane's height in baselines gives the baseline, b = b0 tz / tz_fit, fused (in log) with
        # the prior's baseline.
        s_rho = sigma_fit / tz_fit
        w_geo, x_geo = 1.0 / s_rho**2, math.log(prior.baseline * prior.tz / tz_fit)
        w_b, x_b = (prior.baseline / s_b) ** 2, math.log(prior.baseline)
        x = (w_geo * x_geo + w_b * x_b) / (w_geo + w_b)
        baseline = math.exp(x)
        return {"baseline": baseline, "sigma_baseline": baseline * (w_geo + w_b) ** -0.5, "tz": prior.tz,
                "sigma_tz": 0.0, "ratio": tz_fit / prior.baseline}  # fmt: skip
    if not (math.isfinite(s_tz) and math.isfinite(s_b) and s_tz > 0 and s_b > 0 and prior.tz > 0 and tz_fit > 0):
        return None
    rho, s_rho = math.log(tz_fit / prior.baseline), sigma_fit / tz_fit
    w_b, x_b = (prior.baseline / s_b) ** 2, math.log(prior.baseline)
    w_t, x_t = 1.0 / ((s_tz / prior.tz) ** 2 + s_rho**2), math.log(prior.tz) - rho
    x, s_x = (w_b * x_b + w_t * x_t) / (w_b + w_t), (w_b + w_t) ** -0.5
    w_prior, w_geo = (prior.tz / s_tz) ** 2, 1.0 / (s_x**2 + s_rho**2)
    y = (w_prior * math.log(prior.tz) + w_geo * (x + rho)) / (w_prior + w_geo)
    baseline, tz = math.exp(x), math.exp(y)
    return {
        "baseline": baseline,
        "sigma_baseline": baseline * s_x,
        "tz": tz,
        "sigma_tz": tz * (w_prior + w_geo) ** -0.5,
        "ratio": tz_fit / prior.baseline,
    }


def refine(
    left,
    right,
    prior: StereoRig,
    prior_sigma: dict[str, float] | None = None,
    rectified: bool = True,
    *,
    ref: tuple[float, float] | None = None,
    min_depth: float = 3.0,
    upsample: bool | None = None,
    ground_options: dict[str, Any] | None = None,
    feature_method: str = "sift",
) -> RefineResult:
    """Refine ``prior`` (at the images' resolution) with the pair's geometry.

    left, right: uint8 HxW(x3) arrays, float arrays in [0, 1] or torch (C, H, W). prior_sigma: 1-sigma of
    the prior's fields (section-1 units); a field without one is uninformative, so a reliable geometric fit
    replaces it (the ``geometric`` setting: true intrinsics given, pose from geometry alone). ref: the
    reference pixel (u, v) whose matched disparity goes to ``diagnostics["disparity"]``. min_depth (m) sets
    the disparity search range fx * baseline / min_depth. ground_options: keywords of
    :func:`stereocalib.refine.ground.fit_ground`.
    """
    left, right = _check_inputs(left, right, prior)
    prior_sigma = dict(prior_sigma or {})
    diagnostics: dict[str, Any] = {"rectified": rectified}
    warnings: list[str] = []
    disparity = None
    changes: dict[str, float] = {}
    sigma = {k: float(prior_sigma.get(k, math.nan)) for k in RIG_FIELDS}
    if rectified:
        values, fused_sigma, disparity, diag, warns = _refine_ground(
            left, right, prior, prior_sigma, ref, min_depth, upsample, ground_options
        )
        changes.update(values)
        sigma.update(fused_sigma)
        diagnostics.update(diag)
        warnings.extend(warns)
    else:
        t0 = time.perf_counter()
        pose = estimate_relative_pose(left, right, prior, method=feature_method)
        right_camera = {
            "pitch": pose.pitch,
            "yaw": pose.yaw,
            "roll": pose.roll,
            **dict(zip(("tx", "ty", "tz"), (float(x) for x in pose.translation))),
        }
        diagnostics.update(
            seconds_matching=time.perf_counter() - t0,
            right_camera=right_camera,
            essential={
                "reliable": pose.reliable,
                "reason": pose.reason,
                "n_matches": pose.n_matches,
                "n_inliers": pose.n_inliers,
                "sigma_angle": pose.sigma_angle,
            },
        )
        if not pose.reliable:
            warnings.append(f"essential-matrix pose not used ({pose.reason}); the right camera is taken as rectified")
        warnings.append("pitch, roll and tz kept from the prior: the ground-plane fit needs a rectified pair")
    sigma = {k: (s if math.isfinite(s) else math.nan) for k, s in sigma.items()}
    rig = StereoRig(**{**prior.to_dict(), **changes})
    return RefineResult(rig=rig, sigma=sigma, diagnostics=diagnostics, warnings=warnings, disparity=disparity)
