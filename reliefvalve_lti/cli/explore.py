"""The ``explore`` subcommand: the interactive explorer as a local web page."""
from __future__ import annotations

import json
import sys

from .common import resolve, CLIError


def register(sub, common):
    p = sub.add_parser("explore", parents=[common],
                       help="interactive explorer in the browser: sliders for d_r2, flow and V_A; poles, Bode, step",
                       description="Serve the interactive explorer as a local web page (127.0.0.1 only): sliders for "
                                   "the orifice d_r2, the flow and the volume V_A and a choice of valve, with the pole "
                                   "map and its modes, the Bode plots of the main and pilot loops and of the coupled "
                                   "p_s/Q, the nonlinear step response with its metrics, and a one-line verdict. "
                                   "--params/--set give the starting valve, --flow the starting flow, the line options (or a "
                                   "[circuit] table in --params) the starting inlet line. Prints the "
                                   "address (with --json: {\"url\": ...}); stops on Ctrl-C. Needs the 'explore' "
                                   "extra: pip install 'reliefvalve_lti[explore]'.")
    p.add_argument("--port", metavar="N", default=None,
                   help="TCP port on 127.0.0.1 (default: a free port)")
    p.add_argument("--model", choices=["original", "contrast"], default="original",
                   help="valve variant shown first (default: original)")
    p.add_argument("--open", action="store_true", help="also open the page in the default browser")
    p.set_defaults(func=cmd_explore, circuit_ok=True, staged=False)


def _port(text):
    if text is None:
        return None
    try:
        port = int(text)
    except ValueError:
        raise CLIError(f"--port: {text!r} is not a port number (1-65535)") from None
    if not 1 <= port <= 65535:
        raise CLIError(f"--port: {port} is not a port number (1-65535)")
    return port


def cmd_explore(args):
    from ..explorer import serve
    port = _port(args.port)
    params, flow = resolve(args)

    def ready(url):
        print(json.dumps({"url": url}) if args.json else f"reliefvalve explorer: {url} (Ctrl-C to stop)", flush=True)

    try:
        serve(params, flow=flow, model=args.model, port=port, show=args.open, on_ready=ready, circuit=args.circuit)
    except OSError as exc:
        raise CLIError(f"--port: cannot listen on 127.0.0.1:{port}: {exc.strerror or exc}") from None
    except KeyboardInterrupt:
        pass
    print("reliefvalve explorer: stopped", file=sys.stderr, flush=True)
    return 0
