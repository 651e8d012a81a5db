"""Regenerate Fig. 4.7 / Tables 4.9, A.1-A.4: optimal designs of every architecture.

    PYTHONPATH=. nice -n 10 python scripts/fig47.py --n 32,eecvt=128 --budget 0,eecvt=6 \
        --timeout 240 --work results/fig47 --out docs/results/design

Resumable: the sweeps are SQLite stores (hevgym.design.sweep) and every other true
evaluation is cached in ``<work>/evals.db``; re-running the same command repeats nothing.
``--report-only`` rebuilds the table and figure from the stores. The method is described in
:mod:`hevgym.design.fig47`.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from hevgym.design import surrogate as sg
from hevgym.design.costs import combined_mpg
from hevgym.design.evaluator import evaluate_static
from hevgym.design.fig47 import (
    ALPHAS,
    ARCHITECTURES,
    EvalCache,
    ScreenedEvaluator,
    pull_inside,
    refine,
    starts_for,
    summary_row,
    true_j,
)
from hevgym.design.fig47_report import figure, front_summary, front_table, markdown_table
from hevgym.design.optimize import optimise
from hevgym.design.sweep import balanced, load_results, run_sweep
from hevgym.errors import ConfigError


def _sizes(text: str) -> dict[str, int]:
    """``"96"`` or ``"96,eecvt=128"``: a count per architecture (``"*"``: the others)."""
    out: dict[str, int] = {}
    for part in text.split(","):
        name, _, value = part.rpartition("=")
        if name and name not in ARCHITECTURES:
            raise argparse.ArgumentTypeError(f"--n: unknown architecture {name!r}")
        out[name or "*"] = int(value)
    if "*" not in out:
        raise argparse.ArgumentTypeError(f"{text!r}: give a default count first, e.g. 32,eecvt=128")
    return out


def _text(sizes: dict[str, int]) -> str:
    return ",".join(str(v) if k == "*" else f"{k}={v}" for k, v in sizes.items())


def _sweep_rows(db: Path) -> tuple[np.ndarray, list[dict], int, int]:
    rows = load_results(db)
    ok = rows["feasible"] & balanced(rows)
    n_ecms = int(sum(not str(e or "").startswith("not run") for e in rows["error"]))
    n_timeout = int(sum(str(e or "").startswith("timeout") for e in rows["error"]))
    results = [
        {
            "feasible": True,
            "violations": [],
            "mpg_udds": float(rows["mpg_udds"][i]),
            "mpg_hwfet": float(rows["mpg_hwfet"][i]),
            "mpg_combined": float(rows["mpg_combined"][i]),
            "j_c": float(rows["j_c"][i]),
        }
        for i in np.flatnonzero(ok)
    ]
    return rows["x"][ok], results, n_ecms, n_timeout


def _fit(x: np.ndarray, results: list[dict], seed: int) -> tuple[dict, dict]:
    models, info = {}, {}
    for key in ("mpg_udds", "mpg_hwfet"):
        y = np.array([r[key] for r in results])
        searched, res, _ = sg.search_orders(x, y, seed=seed)
        # The orders come from the 80/20 search; the model used is refitted on all designs.
        models[key] = sg.PolynomialSurrogate.fit(x, y, searched.orders)
        info[key] = {
            "orders": list(searched.orders),
            "n_terms": searched.n_terms,
            "validation_residual": res,
        }
    return models, info


def run_architecture(arch: str, args: argparse.Namespace, cache: EvalCache) -> list[dict]:
    db = Path(args.work) / f"sweep_{arch}.db"
    t0 = time.perf_counter()
    n = args.n.get(arch, args.n["*"])
    budget = args.budget.get(arch, args.budget["*"])
    summary = run_sweep(
        n,
        args.seed,
        db,
        ScreenedEvaluator(arch, args.timeout),
        workers=args.workers,
        progress=False,
        settings={"evaluator": "screened", "architecture": arch, "timeout_s": args.timeout},
    )
    x_ok, res_ok, n_ecms, n_timeout = _sweep_rows(db)
    if len(res_ok) < 3:
        raise ConfigError(f"{arch}: {len(res_ok)} feasible swept designs; sweep more (--n)")
    print(f"[{arch}] sweep: {summary['n_done']} designs, {n_ecms} ECMS-evaluated, "
          f"{len(res_ok)} feasible, {summary['wall_s']:.0f} s", flush=True)  # fmt: skip
    models, fit_info = _fit(x_ok, res_ok, args.seed)

    def predict(x):
        return models["mpg_udds"].predict(x), models["mpg_hwfet"].predict(x)

    def predict_comb(x):
        return combined_mpg(*predict(x))

    def feasible_static(x):
        return not evaluate_static(x)["violations"]

    def evaluate_many(xs):
        return cache.evaluate_many(arch, xs)

    rows = []
    for alpha in args.alpha:
        j_swept = np.array([true_j(r, alpha) for r in res_ok])
        starts = starts_for(x_ok, j_swept, 3, args.starts, args.seed)
        opt = optimise(predict, alpha, starts, with_deviation=False)
        k = int(np.argmin(j_swept))
        x_opt = pull_inside(opt.x, x_ok[k], feasible_static)
        (checked,), _ = evaluate_many([x_opt])
        candidates = [(x_ok[k], res_ok[k], "sweep"), (x_opt, checked, "surrogate optimum")]
        x0, r0, origin = min(candidates, key=lambda c: true_j(c[1], alpha))
        ref = refine(x0, r0, alpha, evaluate_many, predict_comb, feasible_static, budget=budget)
        row = summary_row(arch, alpha, ref.result, ref.x)
        row.update(
            surrogate_mpg_combined=float(predict_comb(ref.x[None])[0]),
            refined_from=origin,
            best_swept={**summary_row(arch, alpha, res_ok[k], x_ok[k])},
            surrogate_optimum={
                **summary_row(arch, alpha, checked, x_opt),
                "predicted_mpg_combined": float(predict_comb(x_opt[None])[0]),
                "error": checked.get("error"),
            },
            n_true={
                "sweep_ecms": n_ecms,
                "check": 1,
                "refine": len([p for h in ref.history for p in h["polled"]]),
            },
            refine_history=ref.history,
            refine_stop="converged" if ref.converged else "budget",
            refine_final_step=ref.final_step,
            surrogate=fit_info,
            n_sweep=n,
            n_sweep_feasible=len(res_ok),
            n_sweep_timeout=n_timeout,
        )
        row["n_true"]["total"] = sum(row["n_true"].values())
        rows.append(row)
        print(f"[{arch}] alpha={alpha:g}: J {row['j']:.3f}, mpg {row['mpg_combined']}, "
              f"J_c {row['j_c']:.2f}, from {origin}, refine {row['refine_stop']}; "
              f"surrogate optimum "
              f"pred {row['surrogate_optimum']['predicted_mpg_combined']:.2f} true "
              f"{checked.get('mpg_combined')}; refine evals {row['n_true']['refine']} "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)  # fmt: skip
    return rows


def _write_report(rows: list[dict], work: Path, out: Path) -> None:
    fronts = {}
    for arch in dict.fromkeys(r["architecture"] for r in rows):
        _, res, _, _ = _sweep_rows(work / f"sweep_{arch}.db")
        jc = np.array([r["j_c"] for r in res])
        mpg = np.array([r["mpg_combined"] for r in res])
        fronts[arch] = {"n_feasible": len(res), **front_summary(jc, mpg)}
    (out / "fig47.md").write_text(
        markdown_table(rows) + "\nPareto fronts of the sweeps:\n\n" + front_table(fronts)
    )
    figure(rows, out / "fig47.png")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--n", type=_sizes, default=_sizes("32,eecvt=128"),
        help="LHS designs per architecture: N, or ARCH=N,... with a default N first",
    )  # fmt: skip
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--budget", type=_sizes, default=_sizes("6"),
        help="refinement true evals per case: N, or N,ARCH=N,...",
    )  # fmt: skip
    p.add_argument("--starts", type=int, default=5, help="extra LHS starts for SLSQP")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--timeout", type=float, default=240.0, help="wall s per evaluation")
    p.add_argument("--alpha", type=float, nargs="+", default=list(ALPHAS))
    p.add_argument("--arch", nargs="+", default=list(ARCHITECTURES), choices=ARCHITECTURES)
    p.add_argument("--work", default="results/fig47", help="SQLite stores")
    p.add_argument("--out", default="docs/results/design", help="fig47.json/.md/.png")
    p.add_argument("--report-only", action="store_true", help="rebuild table and figure")
    args = p.parse_args(argv)
    work, out = Path(args.work), Path(args.out)
    work.mkdir(parents=True, exist_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "fig47.json"
    done = json.loads(path.read_text())["rows"] if path.exists() else []
    if args.report_only:
        _write_report(done, work, out)
        return 0
    cache = EvalCache(work / "evals.db", workers=args.workers, timeout_s=args.timeout)
    try:
        for arch in args.arch:
            try:
                rows = run_architecture(arch, args, cache)
            except ConfigError as exc:  # one architecture failing leaves the others to run
                print(f"[{arch}] not done: {exc}", flush=True)
                continue
            done = [r for r in done if r["architecture"] != arch] + rows
            done.sort(key=lambda r: (ARCHITECTURES.index(r["architecture"]), r["alpha"]))
            niceness = os.nice(0)  # the level this run has, not a fixed one
            command = "PYTHONPATH=. " + (f"nice -n {niceness} " if niceness else "") + (
                "python scripts/fig47.py "
            ) + " ".join(
                [f"--n {_text(args.n)}", f"--seed {args.seed}", f"--budget {_text(args.budget)}",
                 f"--starts {args.starts}", f"--timeout {args.timeout:g}",
                 f"--workers {args.workers}", f"--work {args.work}", f"--out {args.out}"]
            )  # fmt: skip
            path.write_text(json.dumps({"command": command, "rows": done}, indent=1))
            _write_report(done, work, out)
    finally:
        cache.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
