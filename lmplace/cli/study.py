"""``lmplace study``: run a study spec (resumable) and report on it."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from lmplace.cli._common import console

app = typer.Typer(help="Run studies that compare layouts with localization runs, and report.",
                  no_args_is_help=True)


@app.command("run")
def run_command(
    spec_path: Path = typer.Argument(..., help="Study spec (TOML)."),
    out: Path = typer.Option(..., "--out", help="Output folder (re-run to resume)."),
    executor: str = typer.Option(None, "--executor",
                                 help="Executor plugin (serial, process, dask); default: the "
                                      "spec's."),
    address: str = typer.Option(None, "--address",
                                help="Dask scheduler address (dask executor)."),
    workers: int = typer.Option(None, "--workers", help="Worker processes."),
) -> None:
    """Run or resume a study; results go to OUT/results.csv as trials finish."""
    from lmplace.registry import get_registry
    from lmplace.study.runner import run_study
    from lmplace.study.spec import load_spec

    spec = load_spec(spec_path)
    name = executor or spec.executor
    options = dict(spec.executor_options) if name == spec.executor else {}
    if address:
        options["address"] = address
    if workers:
        options["workers"] = workers
    registry = get_registry()
    registry.get("executor", name)
    progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                        MofNCompleteColumn(), TextColumn("{task.fields[rate]}"),
                        TimeElapsedColumn(), TextColumn("left"), TimeRemainingColumn(),
                        console=Console(stderr=True))
    with progress, registry.create("executor", name, **options) as ex:
        task = progress.add_task("layouts", total=None, rate="")
        state = {"first": None}

        def on_trial(done: int, total: int) -> None:
            elapsed = progress.tasks[0].elapsed or 0.0
            if state["first"] is None:
                state["first"] = (done, elapsed)
            d0, t0 = state["first"]
            rate = (done - d0) / (elapsed - t0) if elapsed > t0 and done > d0 else 0.0
            progress.update(task, description="trials", completed=done, total=total,
                            rate=f"{rate:.2f}/s" if rate else "")

        result = run_study(spec, out, executor=ex, on_trial=on_trial,
                           progress=lambda msg: progress.update(task, description=msg))
    console.print(f"{spec.name}: {result.n_trials} trials ({result.n_skipped} already done, "
                  f"{result.n_run} run) in {result.seconds:.0f} s with {name}; results in "
                  f"{out}/results.csv. Next: lmplace study report {out}")


@app.command("report")
def report_command(
    out: Path = typer.Argument(..., help="A study's output folder."),
) -> None:
    """Write figures (Fig. 2-5), summary and paired-test tables and report.md into OUT/report;
    print one headline per environment (greedy's fraction at the last step, the tests)."""
    from lmplace.study.report import make_report
    from lmplace.study.statistics import ALPHA

    report = make_report(out)
    better = sum(t["better"] for t in report.tests)
    real = ""
    if report.real_tests:
        real = (f"; on logs in {sum(t['better'] for t in report.real_tests)} of "
                f"{len(report.real_tests)}")
    console.print(f"wrote {report.markdown} ({len(report.figures)} figure files; greedy better "
                  f"(paired Wilcoxon, Holm-adjusted p < {ALPHA}) in {better} of "
                  f"{len(report.tests)} comparisons{real})", soft_wrap=True)
    for line in report.headlines:
        console.print(f"headline: {line}", soft_wrap=True, highlight=False)
