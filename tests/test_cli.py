"""The one command-line style (dos_envs.plumbing.cli): switches, lists, JSON objects, positional words, defaults in
--help, refusals from __post_init__, and subcommands with a default one; then every command's --help."""
from __future__ import annotations

import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pytest

from dos_envs.plumbing.cli import option, parse_args, parse_command

REPO = Path(__file__).resolve().parents[1]


@dataclass
class Fit:
    """Fit a model.

    A second paragraph."""

    config: str = option(help="the config file")
    overrides: list[str] = option(help="key=value overrides", positional=True, default_factory=list)
    resume: bool = option(False, "continue the run")
    cases: Sequence[int] | None = option(None, "cases to run")
    kwargs: dict = option(help="constructor arguments", default_factory=dict)
    split: str = option("val", "the split", choices=("val", "train"))
    rate: float = option(0.5, "a rate in [0, 1]")

    def __post_init__(self) -> None:
        if not 0 <= self.rate <= 1:
            raise ValueError(f"--rate must be in [0, 1], got {self.rate}")


@dataclass
class Draw:
    """Draw a run."""

    run: str = option("runs/x", "the run folder")
    record_visibility: bool = option(True, "also draw what was seen")


COMMANDS = {"fit": Fit, "draw": Draw}


def test_options_and_positional_words_mix_in_any_order():
    args = parse_args(Fit, ["--config", "c.yaml", "a=1", "--resume", "b=[1,2]", "--rate", "0.2"])
    assert args == Fit(config="c.yaml", overrides=["a=1", "b=[1,2]"], resume=True, rate=0.2)  # no comma splitting


def test_a_list_takes_several_values_each_comma_separated_and_a_dict_json():
    args = parse_args(Fit, ["--config", "c", "--cases", "1,2", "3", "--kwargs", '{"gain": 0.5}'])
    assert args.cases == [1, 2, 3] and args.kwargs == {"gain": 0.5}


def test_a_switch_is_set_cleared_or_given_a_value():
    assert parse_args(Draw, ["--no-record-visibility"]).record_visibility is False
    assert parse_args(Draw, ["--record_visibility=false"]).record_visibility is False
    assert parse_args(Draw, ["--record-visibility=yes"]).record_visibility is True
    assert parse_args(Draw, []).record_visibility is True


@pytest.mark.parametrize(("argv", "message"), [
    (["--cases", "1,x"], "argument --cases: expected comma-separated integers, got '1,x'"),
    (["--kwargs", "[1]"], "--kwargs must be a JSON object"),
    (["--resume=maybe"], "argument --resume: not a boolean: 'maybe'"),
    (["--rate", "2"], "--rate must be in [0, 1], got 2.0"),
    (["--split", "test"], "argument --split: invalid choice: 'test'"),
])
def test_a_bad_value_is_named_and_exits_2(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        parse_args(Fit, ["--config", "c", *argv], prog="fit")
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert f"fit: error: {message}" in err, err


def test_help_lists_every_option_with_its_default(capsys):
    with pytest.raises(SystemExit):
        parse_args(Fit, ["--help"], prog="fit")
    text = " ".join(capsys.readouterr().out.split())
    assert text.startswith("usage: fit [-h] --config CONFIG") and "Fit a model. A second paragraph." in text
    for line in ("--config CONFIG the config file (required)", "--resume, --no-resume continue the run (default: False)",
                 "--kwargs JSON constructor arguments (default: {})", "--split {val,train} the split (default: val)",
                 "--rate RATE a rate in [0, 1] (default: 0.5)", "overrides key=value overrides (default: none)"):
        assert line in text, line


def test_subcommands_and_the_default_one(capsys):
    assert parse_command(COMMANDS, ["draw", "--run", "r"], prog="tool") == ("draw", Draw(run="r"))
    assert parse_command(COMMANDS, ["--config", "c", "k=v"], prog="tool", default="fit") == \
        ("fit", Fit(config="c", overrides=["k=v"]))
    assert parse_command(COMMANDS, [], prog="tool", default="draw") == ("draw", Draw())
    with pytest.raises(SystemExit):
        parse_command(COMMANDS, ["--help"], prog="tool", default="fit")
    text = " ".join(capsys.readouterr().out.split())
    assert "commands (default: fit): COMMAND fit Fit a model. draw Draw a run." in text
    assert "`tool [options]` is `tool fit [options]`" in text
    with pytest.raises(SystemExit):
        parse_command(COMMANDS, ["draw", "--help"], prog="tool", default="fit")
    assert "usage: tool draw [-h] [--run RUN]" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_info:
        parse_command(COMMANDS, ["paint"], prog="tool")
    assert exit_info.value.code == 2 and "invalid choice: 'paint'" in capsys.readouterr().err


# every command: its `--help` usage line starts with this name (scripts are named by argparse after their file)
COMMAND_LINES = {
    "dos-bench": ["-m", "dos_envs.benchmark"],
    "dos-collect": ["-m", "experts.dataset.collect"],
    "dos-collect run": ["-m", "experts.dataset.collect", "run"],
    "dos-collect stats": ["-m", "experts.dataset.collect", "stats"],
    "dos-dashboard": ["-m", "dos_envs.tools.dashboard"],
    "dos-train": ["-m", "reasonnet_agent.train"],
    "dos-train train": ["-m", "reasonnet_agent.train", "train"],
    "dos-train eval": ["-m", "reasonnet_agent.train", "eval"],
    "dos-train plot": ["-m", "reasonnet_agent.train", "plot"],
    "dos-train ablations": ["-m", "reasonnet_agent.train", "ablations"],
    "dos-rl": ["-m", "rl_agent.train"],
    "python -m dos_envs.benchmark.compare": ["-m", "dos_envs.benchmark.compare"],
    **{p.name: [f"diagnostics/{p.name}"] for p in sorted((REPO / "diagnostics").glob("*.py"))},
}
PARENTS = ("dos-collect", "dos-train")


def help_entries(text: str) -> dict[str, str]:
    """Option (or command) -> its help, from the sections of an argparse --help (not its description): an
    entry starts at a line indented by 2 or 4, and goes on over the lines indented deeper."""
    entries, section, current = {}, None, None
    for line in text.splitlines():
        indent = len(line) - len(line.lstrip())
        if line.strip() and indent == 0:
            section, current = (line if line.endswith(":") else None), None
        elif section is None or not line.strip():
            current = None
        elif indent in (2, 4):
            current = line.split()[0].rstrip(",")
            entries[current] = line
        elif current is not None:
            entries[current] += " " + line.strip()
    return {k: " ".join(v.split()) for k, v in entries.items()}


@pytest.mark.parametrize("command", list(COMMAND_LINES))
def test_every_command_shows_its_options_with_their_defaults(command):
    done = subprocess.run([sys.executable, *COMMAND_LINES[command], "--help"], cwd=REPO, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert " ".join(done.stdout.split()).startswith(f"usage: {command} [-h]"), done.stdout
    entries = help_entries(done.stdout)
    if command in PARENTS:
        assert "COMMAND" in entries and "(default: " in done.stdout.split("COMMAND")[1]
        return
    undocumented = [k for k, v in entries.items() if k not in ("-h", "COMMAND") and "(default: " not in v
                    and "(required)" not in v]
    assert not undocumented, undocumented
