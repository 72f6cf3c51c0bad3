"""Build the results table, the figures and ``docs/results.md`` from the runs of the sweeps.

    python -m trainers.report --scaling multirun/facmac multirun/qlearning --ablation multirun/ablation --out docs

Every run folder holds the ``results.json`` its trainer wrote; nothing is re-trained here (the example day re-runs
one trained actor and the baseline on one held-out day).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
from pathlib import Path

import pandas as pd
import torch
from omegaconf import OmegaConf

from local_flex.evaluation import BaselinePolicy
from local_flex.evaluation import figures as figs
from local_flex.evaluation.results import RESULTS_NAME, load_runs, markdown_table, summarise
from local_flex.execution import HomeController
from local_flex.io import atomic_write_bytes, atomic_write_json
from local_flex.system import compile_system
from local_flex.training.setup import job_dataset

METHOD_ORDER = ["facmac", "omq", "oiq", "iql", "maddpg", "iddpg"]


def example_day_traces(run_dir: Path, day: int = 0):
    """The trained actor of ``run_dir`` and the inflexible baseline on one held-out day of that run."""
    # results.json (not config.yaml) carries the run's resolved config for every way a run is launched.
    cfg = OmegaConf.create(json.loads((run_dir / RESULTS_NAME).read_text())["config"])
    dataset = job_dataset(cfg)
    params, days = dataset.params, dataset.evaluation[day : day + 1]
    controller = HomeController.load(run_dir / "actor.pt")
    policies = {
        "inflexible baseline": (BaselinePolicy(params, "inflexible"), "hourly", None),
        "FACMAC (coordinated)": (
            controller.policy_for(compile_system(params).action_names),
            controller.spec.mode,
            controller.spec.observation(),
        ),
    }
    traces = figs.day_traces(days, params, policies)
    price = days["price_gbp_per_kwh"][0].double().numpy()
    carbon = days["carbon_g_per_kwh"][0].double().numpy() * params.grid.scc_gbp_per_tco2 * 1e-6
    return traces, price + carbon, price, carbon, params.dt_h


def ordered(frame: pd.DataFrame) -> pd.DataFrame:
    rank = {m: i for i, m in enumerate(METHOD_ORDER)}
    return frame.sort_values(["method", "n_homes"], key=lambda s: s.map(rank) if s.name == "method" else s)


def band(row, key: str, digits: int = 2, scale: float = 1.0) -> str:
    m, lo, hi = (row[f"{key}_{p}"] * scale for p in ("median", "p25", "p75"))
    if math.isnan(m):
        return "-"
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scaling", nargs="+", required=True, help="folders with the method x homes x seeds runs")
    parser.add_argument("--ablation", nargs="*", default=[], help="folders with the ablation runs")
    parser.add_argument("--out", type=Path, default=Path("docs"))
    parser.add_argument("--example-homes", type=int, default=30, help="fleet size of the example day's FACMAC run")
    parser.add_argument("--commands", nargs="*", default=[], help="the command lines of the sweeps, for the page")
    parser.add_argument("--notes", nargs="*", default=[], help="paragraphs on how the runs were made, for the page")
    args = parser.parse_args()

    runs = load_runs(args.scaling)
    if runs.empty:
        raise SystemExit(f"no results.json under {args.scaling}")
    summary = ordered(summarise(runs))
    fig_dir = args.out / "figures"
    data_dir = args.out / "results"
    atomic_write_bytes(data_dir / "runs.csv", runs.to_csv(index=False).encode())
    atomic_write_bytes(data_dir / "summary.csv", summary.to_csv(index=False).encode())
    figs.savings_vs_homes(summary, fig_dir / "savings_vs_homes.png")
    _, exponents = figs.time_vs_homes(summary, fig_dir / "training_time_vs_homes.png")

    ablation_summary = None
    if args.ablation:
        ablation_runs = load_runs(args.ablation)
        if not ablation_runs.empty:
            ablation_summary = summarise(ablation_runs, by=("ablation", "n_homes"))
            atomic_write_bytes(data_dir / "ablation.csv", ablation_summary.to_csv(index=False).encode())
            figs.ablation(ablation_summary, fig_dir / "ablation.png")

    facmac = runs[(runs["method"] == "facmac")]
    example = facmac[facmac["n_homes"] == args.example_homes].sort_values("seed")
    if not example.empty:
        traces, c_grid, price, carbon, dt_h = example_day_traces(Path(example.iloc[0]["run_dir"]))
        figs.example_day(traces, c_grid, price, carbon, dt_h, fig_dir / "example_day.png")

    ratios = []
    for n in (10, 30, 100):
        f = summary[(summary["method"] == "facmac") & (summary["n_homes"] == n)]
        o = summary[(summary["method"] == "omq") & (summary["n_homes"] == n)]
        if len(f) and len(o):
            ratios.append(
                {
                    "n_homes": n,
                    "omq_over_facmac_time": float(o["train_s_median"].iloc[0] / f["train_s_median"].iloc[0]),
                    "facmac_savings": float(f["savings_median"].iloc[0]),
                    "omq_savings": float(o["savings_median"].iloc[0]),
                    "facmac_fraction": float(f["fraction_of_optimum_median"].iloc[0]),
                    "omq_fraction": float(o["fraction_of_optimum_median"].iloc[0]),
                }
            )
    atomic_write_json(data_dir / "summary.json", {"exponents_n_ge_10": exponents, "omq_vs_facmac": ratios})
    page = render(summary, runs, exponents, ratios, ablation_summary, args.commands, args.notes)
    atomic_write_bytes(args.out / "results.md", page.encode())
    print(f"wrote {args.out / 'results.md'} and figures in {fig_dir}")


def render(summary, runs, exponents, ratios, ablation_summary, commands, notes) -> str:
    table = summary.assign(
        savings_band=[band(r, "savings") for _, r in summary.iterrows()],
        comfort_band=[band(r, "savings_vs_comfort") for _, r in summary.iterrows()],
        fraction_band=[band(r, "fraction_of_optimum", 0, 100.0) for _, r in summary.iterrows()],
        time_band=[band(r, "train_s", 0) for _, r in summary.iterrows()],
    )
    cols = {
        "method": "method",
        "n_homes": "homes",
        "seeds": "seeds",
        "savings_band": "savings [GBP/home/month]",
        "comfort_band": "vs comfort-matched",
        "optimum_savings_median": "optimum's savings",
        "fraction_band": "% of optimum",
        "time_band": "training [s]",
    }
    facmac = summary[summary["method"] == "facmac"]
    facmac_ok = bool(len(facmac)) and bool((facmac[facmac["n_homes"] >= 10]["fraction_of_optimum_median"] >= 0.8).all())
    lines = [
        "# Results: the paper's comparison, reproduced and extended",
        "",
        "Generated by `python -m trainers.report` from the runs' `results.json` files (raw rows: "
        "[results/runs.csv](results/runs.csv); summary: [results/summary.csv](results/summary.csv)). "
        "Savings are per home per month against the paper's inflexible baseline, over the held-out evaluation days "
        "of each run (other seed and calendar days than training, generated data); medians over seeds with the "
        "25th-75th percentiles in brackets. Training time is the wall-clock of a run without its evaluations "
        "(it includes solving the optimum for the demonstrations / optimisation-informed methods).",
        "",
        f"Hardware: {platform.processor() or platform.machine()}, {torch.get_num_threads()} CPU threads, "
        f"{platform.platform()}; torch {torch.__version__}. Runs: {len(runs)}.",
        "",
        "## Commands",
        "",
        "```bash",
        *(commands or ["(see the sweep commands in docs/training.md)"]),
        "```",
        "",
        *(line for note in notes for line in (note, "")),
        "## Savings and training cost per method and fleet size",
        "",
        markdown_table(table, cols),
        "",
        "![savings](figures/savings_vs_homes.png)",
        "",
        "![training time](figures/training_time_vs_homes.png)",
        "",
        "Fitted growth of the training time (log-log slope, n >= 10): "
        + ", ".join(f"{m}: n^{b:.2f}" for m, b in exponents.items() if not math.isnan(b))
        + ".",
        "",
        f"FACMAC reaches >= 80 % of the optimum's savings at every fleet size from 10 homes: "
        f"{'yes' if facmac_ok else 'no'}.",
        "",
    ]
    if ratios:
        lines += [
            "## OMQ against FACMAC, side by side",
            "",
            markdown_table(
                pd.DataFrame(ratios),
                {
                    "n_homes": "homes",
                    "omq_over_facmac_time": "time OMQ / FACMAC",
                    "facmac_savings": "FACMAC savings",
                    "omq_savings": "OMQ savings",
                    "facmac_fraction": "FACMAC fraction",
                    "omq_fraction": "OMQ fraction",
                },
            ),
            "",
        ]
    if ablation_summary is not None:
        abl = ablation_summary.assign(
            savings_band=[band(r, "savings") for _, r in ablation_summary.iterrows()],
            fraction_band=[band(r, "fraction_of_optimum", 0, 100.0) for _, r in ablation_summary.iterrows()],
        )
        lines += [
            "## Ablation (FACMAC, conv/linear actor x hysteresis x supervised loss)",
            "",
            markdown_table(
                abl,
                {
                    "ablation": "preset",
                    "n_homes": "homes",
                    "seeds": "seeds",
                    "savings_band": "savings",
                    "fraction_band": "% of optimum",
                },
            ),
            "",
            "![ablation](figures/ablation.png)",
            "",
        ]
    lines += ["## Example day", "", "![example day](figures/example_day.png)", "", DIFFERENCES]
    return "\n".join(lines) + "\n"


DIFFERENCES = """## Where these figures differ from the paper's, and why

The tables and figures above are regenerated on every run of the command; this discussion is not, and quotes the
runs of 2026-12-16 listed above.

- **Savings are larger.** The paper reports 49.84 GBP/home/month (7.4 % of costs) for FACMAC at 30 homes: 46.51
  from bills, 3.56 from emissions, battery depreciation +0.17 and distribution +0.05 of extra cost. Here emissions
  agree (about 3.5) but bills fall much more and the battery wears much more: with a battery window that is
  feasible all day, V2G arbitrage between the night and the evening peak pays even at 0.0152 GBP/kWh of throughput,
  and the optimum does it too (the *fraction of the optimum* is the comparable quantity). About 36 GBP of the
  savings is comfort: the inflexible baseline heats to the required temperature, the agents and the optimum may
  sit at the lower bound; the comfort-matched column removes that part. The data are this project's generator
  (calibrated to the paper's January statistics), not the paper's samples, and the model follows the specification
  rather than the paper's code (COP applied once on the air node; model.md section 11).
- **FACMAC learns from the optimum's demonstrations by default** (the supervised loss, with gradient to the actor;
  the paper's code gave it none), and each home observes its own day-ahead series (demand, PV, EV availability
  and driving) besides the grid-cost forecast; the paper's actor saw the grid cost only. The ablation shows that
  the demonstrations carry the result: every preset with the supervised loss reaches about 96 % of the optimum at
  10 homes, whatever the actor and hysteresis, and every preset without it stays far below. The paper's ordering
  without demonstrations (linear without hysteresis -13.1, linear with hysteresis 18.4, conv with hysteresis 28.2
  GBP/home/month) is not reproduced: here hysteresis does not help the conv actor without demonstrations.
- **The tabular methods are fast here, and weak.** The marginal rewards of all homes come from one batched
  environment step (O(n) work, exact: homes interact within a step only through the cost sums), and a day of all
  homes is solved jointly by Clarabel in tens of milliseconds; the paper's OMQ ran n + 1 simulations per step and
  its training time grew quadratically (24,670 s for 10 repeats at 30 homes against FACMAC's 693 s). So the
  training-time ratio OMQ / FACMAC is about 1 here, not 39. What limits the tabular methods is quality, and the
  paper's "equal savings" is not reproduced: one aggregated action mu couples battery, heating and flexible load,
  and the three-bin price state does not see the EV's availability; OMQ's savings are about the comfort part alone
  (its savings against the comfort-matched baseline are near zero).
- **FACMAC's training time grows sublinearly** from 10 to 1000 homes because the replay batches are bounded in
  home-days (at most 64 days and 2048 home-days, at least 8 days), so an update costs about the same from 32 to
  256 homes; what grows there is collection and the demonstrations' optimisation, and above 256 homes the 8-day
  floor makes the updates grow with n again (hence the steeper step from 300 to 1000 homes). The price is fewer
  distinct days per batch at large fleets, and the fraction of the optimum slips from about 0.95 to about 0.90 at
  1000 homes.
- **Coordination matters little in this model.** With the paper's loss factor (eps = 4.877e-7 per kWh, about
  1000x smaller than physical because kWh were not converted to W) the cost is almost separable across homes, so a
  good local policy is close to the joint optimum; a larger eps would make coordination matter.
"""


if __name__ == "__main__":
    main()
