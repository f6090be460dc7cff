"""The spread over seeds: one table from several ``celldepth-train evaluate`` reports of one
recipe's seeds on the same frozen test sets.

``python -m celldepth.training.eval.seeds NAME=REPORT_DIR [NAME=REPORT_DIR …] [--out FILE.md]``
reads each
``REPORT_DIR/evaluation.json`` and prints, per test set and contact count, each seed's dense MAE
(µm) with its ratio to Delaunay, the mean ± sample standard deviation over the seeds, and
Delaunay's MAE (the same for every seed: it does not depend on the model). The sets' content
hashes must agree between the reports, so the seeds were scored on the same scenes.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path
from typing import Any


def _row(rows: list[dict[str, Any]], count: int, method: str) -> dict[str, Any]:
    for row in rows:
        if row["count"] == count and row["method"] == method:
            return row
    raise SystemExit(f"no {method} row at {count} contacts")


def table(reports: dict[str, dict[str, Any]]) -> str:
    """Markdown: one line per (set, count), a column per seed."""
    names = list(reports)
    first = reports[names[0]]
    head = " | ".join(f"{n} MAE µm (× Delaunay)" for n in names)
    out = [
        f"| set | contacts | {head} | mean ± sd µm | Delaunay µm |",
        "|---|---|" + "---|" * len(names) + "---|---|",
    ]
    for set_name, ds in first["datasets"].items():
        sha = ds.get("testset", {}).get("sha256")
        for name in names[1:]:
            other = reports[name]["datasets"][set_name].get("testset", {}).get("sha256")
            if other != sha:
                raise SystemExit(f"{set_name}: {name} was scored on other content ({other})")
        for count in sorted(first["counts"], reverse=True):
            delaunay = _row(ds["rows"], count, "delaunay")["mae"]
            maes = [
                _row(reports[n]["datasets"][set_name]["rows"], count, "network")["mae"]
                for n in names
            ]
            cells = " | ".join(f"{m:.3f} ({m / delaunay:.2f})" for m in maes)
            sd = statistics.stdev(maes) if len(maes) > 1 else float("nan")
            out.append(
                f"| {set_name} | {count} | {cells} | {statistics.mean(maes):.3f} ± "
                f"{sd:.3f} | {delaunay:.3f} |"
            )
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("reports", nargs="+", metavar="NAME=REPORT_DIR")
    p.add_argument("--out", type=Path, help="also write the table here")
    args = p.parse_args(argv)
    reports: dict[str, dict[str, Any]] = {}
    for item in args.reports:
        name, sep, folder = item.partition("=")
        if not sep:
            raise SystemExit(f"{item!r}: expected NAME=REPORT_DIR")
        reports[name] = json.loads((Path(folder) / "evaluation.json").read_text())
    text = table(reports)
    print(text, end="")
    if args.out:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
