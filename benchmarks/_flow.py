"""The flow of a benchmark run: ``--re`` and ``--u-max``, as `fem.FlowParameters`."""

from __future__ import annotations

import fem

__all__ = ["add_flow_arguments", "flow_parameters"]


def add_flow_arguments(parser, *, u_max_help="inflow peak velocity"):
    """Add ``--re`` (Reynolds number by the inflow peak, default 100) and ``--u-max``."""
    parser.add_argument("--re", type=float, default=100.0, help="Reynolds number by inflow peak")
    parser.add_argument("--u-max", type=float, default=1.0, help=u_max_help)


def flow_parameters(parser, args):
    """Return the `fem.FlowParameters` of ``--re`` and ``--u-max``, or exit with the cause."""
    if not 0 < args.u_max < float("inf"):  # from_reynolds would blame the viscosity
        parser.error(f"--u-max must be a positive finite velocity, got {args.u_max}")
    try:
        return fem.FlowParameters.from_reynolds(args.re, reference="peak", U_max=args.u_max)
    except ValueError as err:
        parser.error(f"--re {args.re} / --u-max {args.u_max}: {err}")
