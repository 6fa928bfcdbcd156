"""``sphjax validate``: a validation case against its analytic solution."""

from __future__ import annotations

import json
from pathlib import Path

from sphjax.cli.options import COUNT, _add_work, _checked, _limits
from sphjax.cli.outputs import _outputs


def _validate_verb(sub, fmt) -> None:
    v = sub.add_parser(
        "validate", help="compare a case with its analytic solution", formatter_class=fmt
    )
    v.add_argument(
        "case",
        choices=["poiseuille", "couette", "taylor-green", "womersley"],
        help="the analytic case (womersley: alpha 3, amplitude 1, sphjax.analysis.validate.womersley)",
    )
    v.add_argument(
        "--resolution",
        type=COUNT,
        default=None,
        help="particles across the channel (Taylor-Green: along the side); default 20 / 32",
    )
    v.add_argument(
        "--json",
        default=None,
        help="write the result JSON here and the profile PNG beside it (default: print only)",
    )
    v.add_argument(
        "--png", default=None, help="write the profile figure here (default: beside --json)"
    )
    v.add_argument(
        "--overwrite", action="store_true", help="replace the --json and --png sphjax wrote"
    )
    _add_work(v)
    v.set_defaults(func=cmd_validate)


def cmd_validate(args) -> int:
    from sphjax.analysis.validate import plan, plot_profiles, validate
    from sphjax.running import owned

    json_out = None if args.json is None else Path(args.json)
    png = Path(args.png) if args.png else json_out and owned.beside(json_out, ".png", "--json")
    figure = "--png" if args.png else "the figure beside --json"
    _outputs(args, *[(o, p) for o, p in (("--json", json_out), (figure, png)) if p is not None])
    planned = plan(args.case, args.resolution, limits=_limits(args))
    if args.check:
        return _checked(args, planned["size"], json=args.json, png=png and str(png))
    result = validate(args.case, args.resolution, progress=not args.quiet, limits=_limits(args))
    summary = {k: v for k, v in result.items() if k != "profiles"}
    print(json.dumps(summary, indent=1))
    if json_out:
        owned.write_json(json_out, summary)
    if png:
        plot_profiles(result, png)
    return 0
