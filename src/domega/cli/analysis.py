"""CLI commands that measure: ``domega compare`` and ``domega report``."""

from __future__ import annotations

from pathlib import Path

from ..errors import DomegaError
from .common import MAKES_FOLDERS, add_map_flags


def _counts(text: str) -> tuple[int, ...]:
    try:
        counts = tuple(int(c) for c in text.split(",") if c.strip())
    except ValueError:
        raise DomegaError(f"--counts must be a comma-separated list of integers, got {text!r}") from None
    if not counts:
        raise DomegaError("--counts is empty")
    return counts


def cmd_compare(args) -> int:
    from ..api import compare

    rows = compare(args.env, args.brdf, args.output, methods=args.methods, estimators=args.estimators,
                   counts=_counts(args.counts), res=args.res, model=args.model, seed=args.seed, samples=args.samples,
                   negative=args.negative, report_count=args.report_count, scheduler=args.scheduler,
                   progress=not args.quiet, layout=args.layout, nonfinite=args.nonfinite, yaw=args.yaw, tol=args.tol)
    out = Path(args.output)
    print(f"wrote {out / 'results.json'} and {out / 'results.csv'} ({len(rows)} rows)")
    return 0


def cmd_report(args) -> int:
    from ..report.html import write_report

    path = write_report(args.dir, count=args.count, output=args.output, progress=True)
    print(f"wrote {path}")
    return 0


def add_commands(sub) -> None:
    from ..environment.readings import MODELS

    from ..estimator.registry import DEFAULT_ESTIMATORS, ESTIMATORS

    p = sub.add_parser("compare", help="measure every estimator and light set against the reference")
    p.add_argument("env", metavar="ENV", nargs="+", help="environment maps")
    p.add_argument("--brdf", nargs="+", required=True, help="BRDF specs")
    p.add_argument("--methods", nargs="+", default=None, help="light-set methods (default: all)")
    p.add_argument("--estimators", nargs="+", default=None,
                   help=f"estimators (default: all but {', '.join(n for n in ESTIMATORS if n not in DEFAULT_ESTIMATORS)})")
    p.add_argument("--counts", default="4,16,64,256,1024", help="light counts, comma separated")
    p.add_argument("--res", type=int, default=64, help="sphere image size (default 64)")
    p.add_argument("--model", choices=MODELS, default="box", help="reading of the pixels, for the reference and every estimator (default box)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--samples", type=int, default=4, help="cells per region for the -cheap filters, lookups per region for brdf-aggregate")
    p.add_argument("--tol", type=float, default=None, help="the cut's relative error bound per point, luminance "
                   "(default 0.2, registry.CUT_TOL); its rows sweep --counts as node budgets")
    add_map_flags(p)
    p.add_argument("--report-count", type=int, default=None, help="count whose images are kept for the report")
    p.add_argument("--scheduler", default="local",
                   help="'local' (Dask local processes, default), 'sync' (this process) or a Dask scheduler address")
    p.add_argument("--quiet", action="store_true", help="no progress bar (a bar is drawn only on a terminal anyway)")
    p.add_argument("-o", "--output", required=True,
                   help=f"output folder ({MAKES_FOLDERS}); a run stopped by Ctrl-C resumes when started again "
                        "with the same arguments")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("report", help="write a self-contained HTML report of a compare folder")
    p.add_argument("dir", metavar="DIR", help="a folder written by domega compare")
    p.add_argument("--count", type=int, default=None, help="light count to show images for (default: the sweep's)")
    p.add_argument("-o", "--output", default=None, help=f"HTML file (default DIR/report.html; {MAKES_FOLDERS})")
    p.set_defaults(func=cmd_report)
