"""`stereocalib demo`: the main job on a built-in default.

For now a geometry walk-through on a real Cityscapes rig (project a ground point, back-project it, resize);
the predict issue replaces it by calibrating the bundled example pair with the shipped model.
"""

from __future__ import annotations

import math
import sys

from stereocalib.rig import StereoRig

#: The camera file of a real Cityscapes frame (aachen), as published with the dataset.
CITYSCAPES_EXAMPLE = {
    "extrinsic": {"baseline": 0.209313, "pitch": 0.038, "roll": 0.0, "x": 1.7, "y": 0.1, "yaw": -0.0195, "z": 1.22},
    "intrinsic": {"fx": 2262.52, "fy": 2265.3017905988554, "u0": 1096.98, "v0": 513.137},
}


def register(sub) -> None:
    p = sub.add_parser("demo", help="run the main job on the built-in example")
    p.set_defaults(func=run)


def run(args) -> int:
    rig = StereoRig.from_cityscapes_json(CITYSCAPES_EXAMPLE)
    out = sys.stdout
    print("Cityscapes rig (2048x1024):", file=out)
    for k, v in rig.to_dict().items():
        unit = "deg" if k in ("pitch", "yaw", "roll") else ("m" if k in ("baseline", "tx", "ty", "tz") else "px")
        val = math.degrees(v) if unit == "deg" else v
        print(f"  {k:>8} = {val:10.4f} {unit}", file=out)
    print(f"  hfov = {math.degrees(rig.hfov(2048)):.2f} deg, vfov = {math.degrees(rig.vfov(1024)):.2f} deg", file=out)
    X, Y, Z = 20.0, 0.0, 0.0
    u, v, d = rig.vehicle_to_pixel(X, Y, Z)
    print(f"Ground point 20 m ahead (X, Y, Z) = ({X}, {Y}, {Z}) m", file=out)
    print(f"  projects to u = {u:.2f} px, v = {v:.2f} px, disparity = {d:.3f} px", file=out)
    Xb, Yb, Zb = rig.pixel_to_vehicle(u, v, d)
    print(f"  back-projects to ({Xb:.6f}, {Yb:.6f}, {Zb:.6f}) m", file=out)
    small = rig.resized((2048, 1024), (256, 128))
    us, vs, ds = small.vehicle_to_pixel(X, Y, Z)
    print(f"At 256x128: fx = {small.fx:.3f} px, u0 = {small.u0:.3f} px; the point at u = {us:.3f}, "
          f"v = {vs:.3f}, d = {ds:.4f} px", file=out)
    return 0
