"""CLI conventions (docs/design.md, section 7): ``-h``, ``-o``, ``--quiet`` on every command;
plugin choices and their options from the registry; plain-text progress off a terminal."""

from __future__ import annotations

import io

import pytest
import typer
from typer.testing import CliRunner

from lmplace.cli import _add_plugin_commands, get_app, main
from lmplace.cli._common import ProgressReporter, set_quiet


def _commands():
    """``(path, click command)`` for every group and command of the assembled CLI."""
    root = typer.main.get_command(get_app())
    out = []

    def walk(cmd, path):
        out.append((path, cmd))
        for name, sub in getattr(cmd, "commands", {}).items():
            walk(sub, [*path, name])

    walk(root, [])
    return out


COMMANDS = _commands()


def test_the_cli_has_the_expected_commands():
    names = {" ".join(p) for p, _ in COMMANDS}
    assert {"", "maps", "maps make", "maps show", "maps from-log", "uniqueness", "place",
            "localize", "plugins", "study", "study run", "study report"} <= names


@pytest.mark.parametrize("path", [p for p, _ in COMMANDS], ids=lambda p: " ".join(p) or "root")
def test_dash_h_is_help_everywhere(path, capsys):
    assert main([*path, "-h"]) == 0
    assert "Usage" in capsys.readouterr().out


@pytest.mark.parametrize("path, cmd", [(p, c) for p, c in COMMANDS if not hasattr(c, "commands")],
                         ids=lambda v: " ".join(v) if isinstance(v, list) else "")
def test_out_has_dash_o_and_quiet_is_everywhere(path, cmd):
    opts = {o: p for p in cmd.params for o in (*p.opts, *p.secondary_opts)}
    if "--out" in opts:
        assert "-o" in opts and opts["-o"] is opts["--out"], f"{path}: --out without -o"
    assert "--quiet" in opts and "-q" in opts, f"{path}: no --quiet"


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.mark.parametrize("args, words", [
    (["place", "--placer", "greedy", "--radius", "1"],
     ["placer 'greedy' takes no option '--radius'", "known: --epsilon, --count, --max-count, "
                                                    "--extend-to"]),
    (["place", "--placer", "space", "--epsilon", "2"],
     ["placer 'space' takes no option '--epsilon'", "known: --count, --region"]),
    (["place", "--placer", "contour", "--region", "2"],
     ["placer 'contour' takes no option '--region'", "known: --count, --radius"]),
    (["uniqueness", "--engine", "reference", "--tau", "1e-9"],
     ["engine 'reference' takes no option '--tau'"]),
    (["uniqueness", "--engine", "quick"],
     ["unknown engine 'quick' (known: fast, landmark, landmark-fast, reference, streaming)"]),
    (["uniqueness", "--sensor", "sonar"], ["unknown sensor 'sonar' (known: likelihood-field"]),
    (["place", "--engine", "quick"], ["unknown engine 'quick'"]),
])
def test_plugin_choices_and_options_from_the_registry(map_yaml, tmp_path, capsys, args, words):
    cmd, *rest = args
    assert main([cmd, str(map_yaml), "--beams", "11", *rest, "-o", str(tmp_path / "o")]) == 2
    line = _one_error_line(capsys)
    assert all(w in line for w in words), line


def test_executor_flags_the_executor_does_not_take(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text('[[environments]]\nsynthetic = "symmetric"\n[executor]\nplugin = "serial"\n')
    assert main(["study", "run", str(spec), "-o", str(tmp_path / "o"), "--workers", "2"]) == 2
    assert "executor 'serial' takes no option '--workers'" in _one_error_line(capsys)


def test_quiet_silences_summaries_and_progress(map_yaml, tmp_path, capsys):
    assert main(["maps", "make", "office", "-o", str(tmp_path / "a")]) == 0
    assert "wrote" in capsys.readouterr().out
    for args in (["maps", "make", "office", "-o", str(tmp_path / "b"), "--quiet"],
                 ["-q", "maps", "make", "office", "-o", str(tmp_path / "c")],
                 ["uniqueness", str(map_yaml), "--beams", "11", "-o", str(tmp_path / "u"),
                  "-q"]):
        assert main(args) == 0
        captured = capsys.readouterr()
        assert captured.out == "" and captured.err == "", args
    assert (tmp_path / "c" / "map.yaml").is_file() and (tmp_path / "u" / "uniqueness.csv").is_file()
    # the flag does not stick to the next invocation
    assert main(["maps", "make", "office", "-o", str(tmp_path / "d")]) == 0
    assert "wrote" in capsys.readouterr().out


def test_plain_progress_lines_off_a_terminal():
    set_quiet(root=False, command=False)
    stream = io.StringIO()
    with ProgressReporter("trials", interval_s=0.0, stream=stream, terminal=False) as p:
        p.advance(0, 4)
        for k in range(1, 5):
            p.advance(k)
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("trials: 0/4 (0 %)")
    assert lines[-1].startswith("trials: 4/4 (100 %)") and "elapsed" in lines[-1]
    assert "~" in lines[2] and "s left" in lines[2]
    assert "\x1b" not in stream.getvalue(), "no terminal escapes in logs"


def test_plain_progress_is_throttled():
    set_quiet(root=False, command=False)
    stream = io.StringIO()
    with ProgressReporter("rows", 1000, interval_s=3600.0, stream=stream, terminal=False) as p:
        for k in range(1000):
            p.advance(k)
    assert stream.getvalue() == "", "a step shorter than the interval writes nothing"


def test_quiet_progress_writes_nothing():
    set_quiet(command=True)
    try:
        stream = io.StringIO()
        with ProgressReporter("rows", 3, interval_s=0.0, stream=stream, terminal=False) as p:
            p.advance(3)
        assert stream.getvalue() == ""
    finally:
        set_quiet(root=False, command=False)


def test_plugin_commands_join_core_groups(lmplace_registry):
    class Plugin:
        @staticmethod
        @__import__("lmplace").hookimpl
        def lmplace_register_commands(register):
            def hello(name: str = typer.Option("world", "--name")) -> None:
                """Say hello."""
                typer.echo(f"hello {name}")

            register("maps hello", hello, summary="greet")

    lmplace_registry.add_plugin(Plugin(), name="hello-plugin")
    maps = typer.Typer()

    @maps.command("noop")
    def noop() -> None:
        """Nothing."""

    _add_plugin_commands({"maps": maps})
    result = CliRunner().invoke(maps, ["hello", "--name", "lab"])
    assert result.exit_code == 0 and result.output == "hello lab\n"


def test_a_plugin_group_may_not_take_a_core_commands_name(lmplace_registry):
    # `lmplace place ...` builds the core command alone (lmplace.cli._app_for), so a plugin
    # group named "place" would be shadowed there: it is refused in one line instead
    from lmplace.errors import LmplaceError

    class Plugin:
        @staticmethod
        @__import__("lmplace").hookimpl
        def lmplace_register_commands(register):
            register("place", typer.Typer(), summary="another place")

    lmplace_registry.add_plugin(Plugin(), name="place-plugin")
    with pytest.raises(LmplaceError, match="'place': that name is a core command"):
        _add_plugin_commands({"maps": typer.Typer(), "study": typer.Typer()})
