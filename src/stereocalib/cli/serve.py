"""`stereocalib serve`: a web page that calibrates a stereo pair in the browser (the ``[demo]`` extra: gradio).

Examples::

    stereocalib serve                          # http://127.0.0.1:7860/ (this machine only)
    stereocalib serve --host 0.0.0.0 --port 8080

The page takes a left and a right image (or the bundled example), optional known values and whether to refine
with the ground plane, and shows the parameters with their 1-sigma, the warnings and a download of the calibration
file. The same calibration is the API endpoint ``/calibrate`` (gradio_client: ``Client(url).predict(
handle_file(left), handle_file(right), api_name="/calibrate")``, the known-values text an optional third argument
-> the calibration JSON). Open ``/?example`` to start with the example calibrated.
"""

from __future__ import annotations

from stereocalib.cli import add_backend
from stereocalib.errors import StereocalibError


def register(sub) -> None:
    p = sub.add_parser(
        "serve",
        help="a web page (and API endpoint /calibrate) that calibrates a pair in the browser",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=7860, help="port to listen on (default 7860)")
    add_backend(p)
    p.set_defaults(func=run)


def run(args) -> int:
    import os

    if not 0 < args.port < 65536:
        raise StereocalibError(f"--port {args.port}: not a port number (1 to 65535)")
    os.environ.setdefault("GRADIO_ANALYTICS_ENABLED", "False")  # nothing leaves the machine
    try:
        import gradio  # noqa: F401
    except ModuleNotFoundError as e:
        if e.name != "gradio":
            raise
        raise StereocalibError(
            "the web page needs gradio: pip install 'stereocalib[demo]' (or pip install gradio)"
        ) from None
    from stereocalib import web
    from stereocalib.inference.calibrator import Calibrator

    calibrator = Calibrator.load(backend=args.backend)  # once per server, before the first request
    app = web.build_app(calibrator)
    print(f"stereocalib serve: http://{args.host}:{args.port}/ (Ctrl-C to stop)", flush=True)
    try:
        web.launch(app, host=args.host, port=args.port)
    except OSError as e:  # the port is taken or the address cannot be bound
        raise StereocalibError(f"cannot serve on {args.host}:{args.port} ({e}); choose another --port") from None
    return 0
