"""The web page of ``stereocalib serve`` (the ``[demo]`` extra: gradio): calibrate a pair in the browser.

The page takes a left and a right image (or the bundled example pair), optional known values in the ``--known``
syntax (``fx=721.5,baseline=0.54``: px, m, degrees) and whether to refine with the ground plane; it shows the
parameter table (value, 1-sigma, unit, source; angles in degrees), the warnings, a picture of the result
(``stereocalib.viz.overlay`` when the package has it, else the left image) and a download of the calibration in
any of :data:`stereocalib.io.FORMATS`.

The same work is the API endpoint ``/calibrate`` (left image, right image, known-values text -> the calibration
JSON of :meth:`Calibration.to_json`, refined by the ground plane)::

    from gradio_client import Client, handle_file
    Client("http://127.0.0.1:7860/").predict(handle_file("l.png"), handle_file("r.png"), api_name="/calibrate")

The known values are optional (default none; e.g. ``"fx=721.5,baseline=0.54"`` as a third argument; ``doffs=..``
shifts the right image as in ``predict --known``).

User errors (not an image, too large, sizes differ, bad known values) come back as a ``gr.Error`` holding the
:class:`StereocalibError`'s one line; the server keeps serving. One :class:`Calibrator` serves every request.
"""

from __future__ import annotations

import inspect
import json
import math
import os
import tempfile
import threading
from pathlib import Path
from typing import Any

import gradio as gr

from stereocalib.core.params import ANGLES, RIG_FIELDS, UNITS
from stereocalib.errors import StereocalibError
from stereocalib.io import FORMATS

#: File name of the download in each format (a format added later gets ``calibration.<format>``).
FILE_NAMES = {
    "cityscapes": "camera.json",
    "kitti": "calib.txt",
    "kitti-raw": "calib_cam_to_cam.txt",
    "opencv": "calibration.yml",
    "colmap": "cameras.txt",
    "ros": "stereo_camera_info.yaml",
    "kalibr": "camchain.yaml",
}
#: What the format menu shows (a format added later shows its name).
FORMAT_LABELS = {
    "cityscapes": "Cityscapes camera JSON (with uncertainty)",
    "kitti": "KITTI calib text",
    "kitti-raw": "KITTI raw calib_cam_to_cam",
    "opencv": "OpenCV YAML",
    "colmap": "COLMAP cameras.txt",
    "ros": "ROS camera_info (left and right, two YAML documents)",
    "kalibr": "Kalibr camchain.yaml",
}
TABLE_HEADERS = ["parameter", "value", "1-sigma", "unit", "source"]

_shared: dict[str, Any] = {}
_shared_lock = threading.Lock()
_predict_lock = threading.Lock()  # one prediction at a time: the page and the API share one model


def shared_calibrator():
    """The process's one :class:`Calibrator` (the shipped model), loaded on first use."""
    with _shared_lock:
        if "calibrator" not in _shared:
            from stereocalib.inference.calibrator import Calibrator

            _shared["calibrator"] = Calibrator.load()
        return _shared["calibrator"]


def _image_path(image: Any, what: str) -> tuple[Any, str | None]:
    """An input as the page or the API hands it over (a gradio file dict, a path, an array, a PIL image)
    -> (something :func:`stereocalib.core.images.as_rgb` reads, the name the user knows it by)."""
    if image is None:
        raise StereocalibError(f"no {what}: upload a left and a right image, or pick the example pair")
    if isinstance(image, dict):  # gradio FileData (the handler takes the raw payload, see build_app)
        path = image.get("path")
        if not path:
            raise StereocalibError(f"{what}: the upload holds no file; upload it again")
        name = image.get("orig_name") or Path(path).name
        return path, name
    if hasattr(image, "path") and isinstance(getattr(image, "path", None), str):  # a FileData model
        return image.path, getattr(image, "orig_name", None) or Path(image.path).name
    if isinstance(image, str | os.PathLike):
        return image, Path(image).name
    return image, None


def read_inputs(left: Any, right: Any):
    """Decode the pair to (H, W, 3) uint8 RGB, checked (same size, within core.images' limits)."""
    from stereocalib.core.images import as_rgb, check_pair

    arrays, names = [], []
    for image, what in ((left, "left image"), (right, "right image")):
        source, name = _image_path(image, what)
        label = f"{what} {name!r}" if name else what
        try:
            arrays.append(as_rgb(source, what))
        except StereocalibError as e:  # name the file as the user knows it, not by the server's temporary path
            message = str(e)
            if isinstance(source, str | os.PathLike):
                message = message.replace(str(source), label)
            raise StereocalibError(message) from None
        names.append(label)
    check_pair(arrays[0], arrays[1], f"{names[0]} and {names[1]}")
    return arrays[0], arrays[1]


def parse_known_text(text: str | None) -> dict[str, float]:
    """Known values in the ``--known`` syntax (px, m, degrees) -> px, m, rad; empty text is none."""
    from stereocalib.inference.known import parse_known

    if text is None or not str(text).strip():
        return {}
    try:
        return parse_known(str(text))
    except StereocalibError as e:
        raise StereocalibError(str(e).replace("--known", "known values")) from None


def _user_error(e: StereocalibError) -> gr.Error:
    return gr.Error(" ".join(str(e).split()), title="stereocalib", print_exception=False)


def run_calibration(left: Any, right: Any, known_text: str | None = "", refine: bool = True, calibrator=None):
    """The pair's :class:`Calibration` and the decoded left and right images (the right one shifted by a known
    ``doffs``, px); user errors raise gr.Error."""
    from stereocalib.core.images import equalised_principal_points
    from stereocalib.inference.known import split_doffs

    try:
        known, doffs = split_doffs(parse_known_text(known_text))
        a, b = read_inputs(left, right)
        calibrator = calibrator or shared_calibrator()
        with _predict_lock:
            result = calibrator.predict(a, b, refine=bool(refine), known=known, doffs=doffs)
        b = equalised_principal_points(b, doffs)  # the picture sees the pair the calibration saw
    except StereocalibError as e:
        raise _user_error(e) from None
    return result, a, b


def calibrate(left: Any, right: Any, known_text: str | None = "", calibrator=None) -> dict[str, Any]:
    """The ``/calibrate`` endpoint: a rectified pair and optional known values (``fx=721.5,baseline=0.54``; px, m,
    degrees) -> the calibration JSON (Cityscapes camera JSON plus uncertainty, warnings, diagnostics), refined by
    the ground plane."""
    result, _, _ = run_calibration(left, right, known_text, refine=True, calibrator=calibrator)
    return result.to_json()


def parameter_table(result) -> list[list[str]]:
    """Rows of (parameter, value, 1-sigma, unit, source); angles in degrees; unknown values '-'."""
    source = result.diagnostics.get("source", {})
    rows = []
    for name in RIG_FIELDS:
        scale, unit = (math.degrees(1.0), "deg") if name in ANGLES else (1.0, UNITS[name])
        value, sigma = getattr(result.rig, name), result.sigma.get(name, math.nan)
        rows.append(
            [
                name,
                f"{value * scale:.4f}" if math.isfinite(value) else "-",
                f"{sigma * scale:.4g}" if math.isfinite(sigma) else "-",
                unit,
                source.get(name, "-"),
            ]
        )
    hfov = result.hfov_deg
    rows.append(["hfov", f"{hfov:.3f}" if math.isfinite(hfov) else "-", "-", "deg", "from fx and the width"])
    return rows


def warnings_text(result, notes: list[str] = ()) -> str:
    lines = [f"- {w}" for w in result.warnings] + [f"- (page) {n}" for n in notes]
    fit = result.diagnostics.get("refine")
    if fit:
        if fit.get("used"):
            status = (
                f"Ground-plane refinement used: inlier ratio {fit['inlier_ratio']:.2f}, "
                f"residual {fit['residual_m'] * 100:.1f} cm."
            )
        else:
            status = f"Ground-plane refinement not used ({fit.get('reason', 'no reliable ground plane')})."
    else:
        status = "Not refined by the ground plane (the network's estimate and the known values)."
    return ("\n".join(lines) if lines else "No warnings.") + "\n\n" + status


def _downloads_folder() -> str:
    """This process's folder of download files (removed when the process ends)."""
    with _shared_lock:
        if "downloads" not in _shared:
            _shared["downloads"] = tempfile.TemporaryDirectory(prefix="stereocalib-web-")
        return _shared["downloads"].name


def calibration_file(calibration: dict[str, Any] | None, format: str) -> str | None:
    """Write the page's calibration (its JSON) as a ``format`` file in a fresh temporary folder; its path."""
    from stereocalib.io import cityscapes, dumps_calibration

    if not calibration:
        return None
    if format not in FORMATS:
        raise gr.Error(f"unknown calibration format {format!r}; valid formats: {', '.join(FORMATS)}")
    try:
        if format == "cityscapes":  # the native file keeps the uncertainty and diagnostics, as `predict --out` does
            text = json.dumps(calibration, indent=2, allow_nan=False) + "\n"
        else:
            plain = {k: calibration[k] for k in ("extrinsic", "intrinsic") if k in calibration}
            rig = cityscapes.from_dict(plain, "the page's calibration")
            size = calibration.get("image_size") or {}
            text = dumps_calibration(rig, format, width=size.get("width"), height=size.get("height"))
    except StereocalibError as e:
        raise _user_error(e) from None
    folder = tempfile.mkdtemp(prefix="file-", dir=_downloads_folder())
    path = Path(folder) / FILE_NAMES.get(format, f"calibration.{format}")
    path.write_text(text, encoding="utf-8")
    return str(path)


def picture(left_rgb, right_rgb, result) -> tuple[Any, list[str]]:
    """``stereocalib.viz.overlay`` of the result when the package has one, else the left image; notes on failure."""
    try:
        from stereocalib import viz
    except ImportError:
        return left_rgb, []
    overlay = getattr(viz, "overlay", None)
    if overlay is None:
        return left_rgb, []
    try:
        try:
            required = [
                p
                for p in inspect.signature(overlay).parameters.values()
                if p.default is p.empty and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)
            ]
        except (TypeError, ValueError):
            required = []
        if len(required) >= 3:  # overlay(left, right, calibration)
            return overlay(left_rgb, right_rgb, result), []
        return overlay(left_rgb, result), []
    except Exception as e:  # a picture is not worth losing the calibration over
        return left_rgb, [f"overlay failed ({type(e).__name__}: {e}); showing the left image"]


def calibrate_page(left: Any, right: Any, known_text: str | None, refine: bool, format: str, calibrator=None):
    """What the page's Calibrate button shows: (parameter table rows, warnings markdown, picture, calibration
    JSON, path of the calibration file in ``format``, the JSON again for the page's state)."""
    result, a, b = run_calibration(left, right, known_text, refine=refine, calibrator=calibrator)
    image, notes = picture(a, b, result)
    calibration = result.to_json()
    return (
        parameter_table(result),
        warnings_text(result, notes),
        image,
        calibration,
        calibration_file(calibration, format),
        calibration,
    )


def build_app(calibrator=None) -> gr.Blocks:
    """The gradio page and its ``/calibrate`` endpoint; ``calibrator``: a loaded Calibrator (default: the shipped
    model, loaded once on the first request)."""
    from stereocalib.assets import example_files

    example = example_files()

    def page(left, right, known_text, refine, format):
        return calibrate_page(left, right, known_text, refine, format, calibrator=calibrator)

    def api(left, right, known_text=""):  # known values are optional: predict(left, right, api_name="/calibrate")
        return calibrate(left, right, known_text, calibrator=calibrator)

    def load_example(request: gr.Request):
        """``/?example``: start with the bundled pair in the inputs (and calibrated)."""
        params = dict(request.query_params) if request is not None else {}
        if "example" not in params:
            return [gr.skip()] * 8
        left = {"path": example["left"], "orig_name": "left.png"}
        right = {"path": example["right"], "orig_name": "right.png"}
        return (example["left"], example["right"], *page(left, right, "", True, "cityscapes"))

    with gr.Blocks(
        title="stereocalib: targetless stereo calibration", analytics_enabled=False, delete_cache=(3600, 86400)
    ) as app:
        gr.Markdown(
            "## stereocalib: calibrate a rectified stereo pair\n"
            "Upload the left and right image of a rectified pair (same size, any format Pillow reads), or pick the "
            "bundled example below. Known values use the `--known` syntax of `stereocalib predict`: "
            "`fx=721.5,baseline=0.54` (px, m, degrees; `height` = tz)."
        )
        with gr.Row():
            left_in = gr.Image(label="left image", type="filepath", sources=["upload", "clipboard"], height=240)
            right_in = gr.Image(label="right image", type="filepath", sources=["upload", "clipboard"], height=240)
        with gr.Row():
            with gr.Column(scale=2):
                known_in = gr.Textbox(
                    value="",  # the API's default: /calibrate takes the known values as an optional argument
                    label="known values (optional)",
                    placeholder="fx=721.5,fy=721.5,u0=609.6,v0=172.9,baseline=0.5327",
                )
                with gr.Row():
                    refine_in = gr.Checkbox(label="refine with the ground plane", value=True)
                    format_in = gr.Dropdown(
                        choices=[(FORMAT_LABELS.get(f, f), f) for f in FORMATS],
                        value="cityscapes",
                        label="download format",
                    )
                go = gr.Button("Calibrate", variant="primary")
            with gr.Column(scale=1):
                gr.Examples(
                    examples=[[example["left"], example["right"], ""]],
                    inputs=[left_in, right_in, known_in],
                    label="the bundled example pair (click to use it)",
                )
        with gr.Row():
            with gr.Column(scale=3):
                table_out = gr.Dataframe(headers=TABLE_HEADERS, label="parameters (1-sigma; angles in degrees)")
                warnings_out = gr.Markdown(label="warnings")
                file_out = gr.File(label="calibration file")
            with gr.Column(scale=2):
                image_out = gr.Image(label="result", type="numpy", interactive=False, format="png")
        with gr.Accordion("calibration JSON", open=False):
            json_out = gr.JSON(label="calibration JSON")
        calibration_state = gr.State(None)
        api_button = gr.Button(visible=False)  # the trigger of the API-only endpoint /calibrate

        outputs = [table_out, warnings_out, image_out, json_out, file_out, calibration_state]
        # The raw payloads (preprocess=False): the images reach the library undecoded, so its size limits and
        # its one-line errors apply before anything decodes them (gradio still checks the files are uploads).
        go.click(
            page,
            [left_in, right_in, known_in, refine_in, format_in],
            outputs,
            preprocess=False,
            api_visibility="private",
            concurrency_id="calibrator",
        )
        format_in.change(calibration_file, [calibration_state, format_in], file_out, api_visibility="private")
        api_button.click(
            api,
            [left_in, right_in, known_in],
            json_out,
            preprocess=False,
            api_name="calibrate",
            concurrency_id="calibrator",
        )
        app.load(
            load_example,
            None,
            [left_in, right_in, *outputs],
            api_visibility="private",
            concurrency_id="calibrator",
        )
    return app


def allowed_paths() -> list[str]:
    """Folders the server may serve files from: the bundled example's."""
    from stereocalib.assets import example_files

    return [str(Path(example_files()["left"]).parent)]


def launch(app: gr.Blocks, host: str = "127.0.0.1", port: int = 7860, **kw):
    """Start serving ``app`` (local only unless ``host`` says otherwise; never a public share link)."""
    return app.queue(default_concurrency_limit=1).launch(
        server_name=host,
        server_port=port,
        share=False,
        show_error=True,
        allowed_paths=allowed_paths(),
        ssr_mode=False,
        **kw,
    )
