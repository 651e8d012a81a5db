"""Build the numbers of docs/RESULTS.md: the harness table with the shipped agents, and curves.

    python scripts/rl_report.py --references runs/ref/references.json \\
        --runs ppo_udds=runs/pre/ppo_udds sac_udds=runs/pre/sac_udds ... \\
        --out docs/results

1. Runs the shipped agents (``agents/pretrained/*.zip``) through the harness
   (:func:`hevgym.evaluation.compare`) on the cycles of the reference JSON (written by
   ``hevgym compare --policies rule,ecms,aecms,dp --json ...``, which is slow because of DP
   and so is run once), merges the rows, fills ``pct_of_dp`` and the ratios to ECMS and
   A-ECMS, prints the Markdown table and writes ``rl_table.json``.
2. Adds the harness rows of each agent to its card (``harness`` key).
3. Draws the learning curves of the given run directories (``rl_learning_curves_*.png``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--references", required=True, help="JSON of hevgym compare (rule..dp)")
    p.add_argument("--runs", nargs="*", default=[], metavar="LABEL=DIR")
    p.add_argument("--out", default="docs/results")
    p.add_argument("--agents", nargs="*", default=None, help="default: every shipped model")
    p.add_argument("--update-cards", action=argparse.BooleanOptionalAction, default=True)
    args = p.parse_args(argv)

    import agents
    from hevgym.evaluation import compare, fill_pct_of_dp, markdown_table

    refs = json.loads(Path(args.references).read_text())["results"]
    cycles = list(dict.fromkeys(r["cycle"] for r in refs))
    models = args.agents or [str(x) for x in sorted(agents.PRETRAINED_DIR.glob("*_eecvt_*.zip"))]
    names = []
    for m in models:
        card = json.loads(Path(m).with_suffix(".json").read_text())
        names.append(f"{card['algo']}:{m}")
    episodes = compare("EECVT-UDDS-v0", names, cycles=cycles, progress=False)
    rows = [dict(r) for r in refs] + [dict(e.row) for e in episodes]
    for r in rows:
        r["pct_of_dp"] = None
    fill_pct_of_dp(rows)
    by = {(r["policy"], r["cycle"]): r for r in rows}
    for r in rows:
        for ref in ("ecms", "aecms"):
            other = by.get((ref, r["cycle"]))
            if other and other["mpg_soc_corrected"]:
                r[f"pct_of_{ref}"] = 100.0 * r["mpg_soc_corrected"] / other["mpg_soc_corrected"]
        if ":" in r["policy"]:
            r["policy"] = Path(r["policy"].split(":", 1)[1]).stem
    print(markdown_table(rows))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "rl_table.json").write_text(json.dumps({"results": rows}, indent=2) + "\n")
    if args.update_cards:
        for m in models:
            stem = Path(m).stem
            card_path = Path(m).with_suffix(".json")
            card = json.loads(card_path.read_text())
            card["harness"] = [
                {
                    k: r.get(k)
                    for k in (
                        "cycle",
                        "mpg_soc_corrected",
                        "soc_correction",
                        "mpg_eq330",
                        "mpg_eq331",
                        "fuel_g",
                        "distance_m",
                        "soc_initial",
                        "soc_final",
                        "pct_of_dp",
                        "pct_of_ecms",
                        "pct_of_aecms",
                    )
                }
                for r in rows
                if r["policy"] == stem
            ]
            card_path.write_text(json.dumps(card, indent=2) + "\n")
    if args.runs:
        from agents.plots import plot_learning_curves

        runs = dict(item.split("=", 1) for item in args.runs)
        lines = {
            c: {
                p: by[(p, c)]["mpg_soc_corrected"]
                for p in ("dp", "ecms", "aecms", "rule")
                if (p, c) in by
            }
            for c in cycles
        }
        groups: dict[str, dict[str, str]] = {}
        for label, d in runs.items():
            groups.setdefault(label.split("/")[0], {})[label] = d
        for group, members in groups.items():
            png = plot_learning_curves(
                members, out / f"rl_learning_curves_{group}.png", references=lines
            )
            print(f"wrote {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
