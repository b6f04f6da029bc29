"""``monoobs agreement EXPORT.csv|MASKSET...``: inter-annotator agreement (docs/agreement.md)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from monoobs.cli import CLIError


def _int(name: str, value: str, minimum: int) -> int:
    try:
        n = int(value)
    except (TypeError, ValueError):
        raise CLIError(f"--{name} must be an integer, got {value!r}") from None
    if n < minimum:
        raise CLIError(f"--{name} must be >= {minimum}, got {n}")
    return n


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "agreement",
        help="inter-annotator agreement: Cohen's/Fleiss' kappa, Krippendorff's alpha, consensus",
        description="Agreement of several annotators' cell labels, from the app's export.csv "
                    "or from one mask set per annotator (the folder name is the annotator): "
                    "Cohen's kappa per pair, Fleiss' kappa, Krippendorff's alpha, percent "
                    "agreement, majority-vote and Dawid-Skene consensus, 95%% CIs by a "
                    "bootstrap over frames.",
    )
    p.add_argument("inputs", nargs="+", metavar="EXPORT.csv|MASKSET",
                   help="one export CSV, or mask-set folders (SET/masks/STEM.png)")
    p.add_argument("--classes", default="4", choices=["4", "2"],
                   help="4 classes, or 2: the paper's wall/object collapse (default 4)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--report", metavar="DIR", default=None,
                   help="write the tables as CSV and heatmap PNGs into DIR")
    p.add_argument("--bootstrap", default="200", metavar="N",
                   help="bootstrap replicates over frames for the CIs (default 200; 0: none)")
    p.add_argument("--seed", default="0", metavar="S", help="bootstrap seed (default 0)")
    p.add_argument("--min-votes", default="1", metavar="K",
                   help="a consensus label needs at least K votes (default 1)")
    p.add_argument("--gold", metavar="GOLD.csv", default=None,
                   help="gold labels (video, frame_index, row, col, label) overriding both "
                        "consensus methods")
    p.add_argument("--cell-size", default="80", metavar="PX",
                   help="cell size for mask sets (default 80, as in the paper)")
    p.add_argument("--per-frame", action="store_true",
                   help="include the per-frame table in --json output")
    p.set_defaults(func=run)


def _fmt(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.3f}"


def _line(name: str, d: dict[str, Any]) -> str:
    ci = d.get("ci95")
    ci_s = f" [{ci[0]:.3f}, {ci[1]:.3f}]" if ci else ""
    why = f" ({d['reason']})" if d.get("reason") else ""
    reading = f" {d['interpretation']}" if d.get("interpretation") else ""
    return f"{name:<22} {_fmt(d['value'])}{ci_s}{reading}{why}  -- {d['cells']}"


def run(args: argparse.Namespace) -> int:
    from monoobs.agreement import agreement_report
    from monoobs.agreement.io import read_gold_csv, read_ratings

    n_boot = _int("bootstrap", args.bootstrap, 0)
    seed = _int("seed", args.seed, 0)
    min_votes = _int("min-votes", args.min_votes, 1)
    cell_size = _int("cell-size", args.cell_size, 1)
    try:
        ratings = read_ratings(args.inputs, cell_size=cell_size)
        gold = read_gold_csv(args.gold) if args.gold else None
    except (ValueError, OSError, UnicodeDecodeError) as exc:
        raise CLIError(str(exc).splitlines()[0] if str(exc) else type(exc).__name__) from None
    report = agreement_report(ratings, classes=int(args.classes), n_boot=n_boot, seed=seed,
                              min_votes=min_votes, gold=gold)
    written = []
    if args.report:
        from monoobs.agreement.report import write_report

        try:
            written = write_report(report, args.report)
        except OSError as exc:
            raise CLIError(f"{args.report}: {exc}") from None
    if args.json:
        json.dump(report.to_dict(per_frame=args.per_frame), sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
        return 0
    d = report.to_dict(per_frame=False)
    print(f"{d['n_ratings']} ratings of {d['n_items']} cells in {d['n_frames']} frames by "
          f"{len(d['annotators'])} annotators ({', '.join(d['annotators'])}); "
          f"{d['classes']} classes; raters per cell {d['raters_per_item']}")
    print(_line("Fleiss' kappa", d["fleiss_kappa"]))
    print(_line("Krippendorff's alpha", d["krippendorff_alpha"]))
    print(_line("percent agreement", d["percent_agreement"]))
    for p in d["cohen_kappa"]:
        print(_line(f"Cohen {p['a']}-{p['b']}", p))
    for a in d["per_annotator"]:
        print(f"{a['annotator']:<22} agreement with consensus {_fmt(a['agreement'])}, "
              f"kappa {_fmt(a['kappa'])}, Dawid-Skene accuracy {_fmt(a['dawid_skene_accuracy'])}")
    for path in written:
        print(f"wrote {path}")
    return 0
