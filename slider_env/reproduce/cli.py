"""``slider-chain reproduce``: the paper's figures and REPRODUCTION.md."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("reproduce", help="reproduce the paper's figures 2-11 and write REPRODUCTION.md")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_const", const="quick", dest="mode",
                   help="reduced run lengths (default; a few minutes)")
    g.add_argument("--full", action="store_const", const="full", dest="mode",
                   help="the paper's run lengths (fig. 6: 1e6 half-cycles per amplitude; hours)")
    p.add_argument("--figs", default=None, help="comma-separated figure numbers (default: 2-11)")
    p.add_argument("--out", default="reproduction", help="output folder (figures, report, store)")
    p.add_argument("--engine", default="local", choices=["local", "ray"])
    p.add_argument("--address", default=None, help="Ray cluster address (with --engine ray)")
    p.add_argument("--workers", type=int, default=None, help="parallel processes (default: all cores)")
    p.add_argument("--draw-only", action="store_true",
                   help="simulate nothing: draw the figures whose runs are complete in the store and "
                        "list the others as pending (for a long --full run under way or stopped)")
    p.set_defaults(func=_cmd, mode="quick")


def _cmd(a) -> int:
    from ..checks import check_int
    from .plan import FIGURES
    from .run import run_reproduction

    if a.workers is not None:
        check_int("--workers", a.workers, 1, 4096)

    figs = FIGURES
    if a.figs:
        try:
            figs = tuple(int(x) for x in a.figs.split(",") if x.strip())
        except ValueError:
            raise ValueError(f"--figs must be comma-separated figure numbers among {FIGURES}, got {a.figs!r}") from None
    path = run_reproduction(a.mode, figs, a.out, engine=a.engine, address=a.address, workers=a.workers,
                            simulate=not a.draw_only)
    print(f"wrote {path}")
    return 0
