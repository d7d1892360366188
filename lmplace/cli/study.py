"""``lmplace study``: run a study spec (resumable) and report on it."""

from __future__ import annotations

from pathlib import Path

import typer

from lmplace.cli._common import ProgressReporter, console

app = typer.Typer(help="Run studies that compare layouts with localization runs, and report.",
                  no_args_is_help=True)


@app.command("run")
def run_command(
    spec_path: Path = typer.Argument(..., help="Study spec (TOML)."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder (re-run to resume)."),
    executor: str = typer.Option(None, "--executor",
                                 help="Executor plugin (serial, process, dask); default: the "
                                      "spec's."),
    address: str = typer.Option(None, "--address",
                                help="Dask scheduler address (dask executor)."),
    workers: int = typer.Option(None, "--workers", help="Worker processes."),
) -> None:
    """Run or resume a study; results go to OUT/results.csv as trials finish."""
    from lmplace._io import output_folder
    from lmplace.cli._common import check_plugin_options
    from lmplace.registry import get_registry
    from lmplace.study.executors import check_workers
    from lmplace.study.runner import check_study_folder, run_study
    from lmplace.study.spec import load_spec

    spec = load_spec(spec_path)
    check_study_folder(spec, output_folder(out))  # refuse early, before any progress output
    name = executor or spec.executor
    options = dict(spec.executor_options) if name == spec.executor else {}
    # which executor takes which option comes from the registry (plugin executors too)
    if address is not None:
        options["address"] = address
    if workers is not None:
        options["workers"] = check_workers(workers, field="--workers")
    registry = get_registry()
    check_plugin_options("executor", name, options,
                         {"address": "--address", "workers": "--workers"})
    with ProgressReporter("layouts") as progress, \
            registry.create("executor", name, **options) as ex:
        def on_trial(done: int, total: int) -> None:
            if progress.description != "trials":
                progress.describe("trials")
            progress.advance(done, total)

        result = run_study(spec, out, executor=ex, on_trial=on_trial,
                           progress=progress.describe)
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
    from lmplace.study.store import completeness_warnings

    for line in completeness_warnings(out):
        typer.echo(f"warning: {line}", err=True)
    report = make_report(out)
    verdicts = []
    if report.tests:
        verdicts.append(f"greedy better (Wilcoxon on the trajectory means, Holm-adjusted p < "
                        f"{ALPHA}) in {sum(t['better'] for t in report.tests)} of "
                        f"{len(report.tests)} comparisons")
    if report.real_tests:
        verdicts.append(f"{'on logs' if report.tests else 'greedy better on logs'} "
                        f"(Wilcoxon on the part means, Holm-adjusted p < {ALPHA}) in "
                        f"{sum(t['better'] for t in report.real_tests)} of "
                        f"{len(report.real_tests)}")
    if not verdicts:
        verdicts.append("no global-localization comparisons (see report.md for tracking)")
    console.print(f"wrote {report.markdown} ({len(report.figures)} figure files; "
                  f"{'; '.join(verdicts)})", soft_wrap=True)
    if report.completeness:
        console.print(report.completeness[0].replace("**", ""), soft_wrap=True,
                      highlight=False)
    for line in report.headlines:
        console.print(f"headline: {line}", soft_wrap=True, highlight=False)
