"""The one command-line parser (``cli.parse``) on its own: types, sections, required keys, forwarding."""
import json
from dataclasses import dataclass, field
from typing import Optional

import pytest

import cli


@dataclass(frozen=True)
class Section:
    units: int = 3


@dataclass
class Settings:
    steps: int = 1
    lr: float = 0.5
    flag: bool = False
    path: Optional[str] = None
    name: str = ""
    model: Section = field(default_factory=Section)

    def __post_init__(self):
        if self.steps > 100:
            raise ValueError("steps must be at most 100")


def test_values_are_typed_and_nested_keys_reach_their_section():
    got = cli.parse(["steps=7", "lr=1e-3", "flag=true", "path=a/b", "name=7", "model.units=9"], Settings)
    assert got == Settings(steps=7, lr=1e-3, flag=True, path="a/b", name="7", model=Section(9))
    assert cli.parse(["steps=2", "steps=5"], Settings).steps == 5  # the last value wins
    assert cli.parse([], Settings, base=Settings(steps=4)).steps == 4


@pytest.mark.parametrize("argv, message", [
    (["stepz=1"], "unknown key 'stepz'; valid keys: steps, lr, flag, path, name, model"),
    (["model.unitz=1"], "unknown key 'unitz'; valid keys of model: units"),
    (["steps=many"], "steps must be int, got 'many'"),
    (["flag=maybe"], "flag must be true or false, got 'maybe'"),
    (["model.units=x"], "model.units must be int, got 'x'"),
    (["steps"], "arguments are key=value, got 'steps'"),
    (["steps=500"], "steps must be at most 100"),
])
def test_mistakes_are_one_line_user_errors(argv, message):
    with pytest.raises(cli.UserError) as e:
        cli.parse(argv, Settings)
    assert message in str(e.value) and "\n" not in str(e.value)


def test_required_keys_and_forwarding():
    with pytest.raises(cli.UserError, match="give name=<label>"):
        cli.parse(["steps=2"], Settings, required={"name": "<label>"})
    got, rest = cli.parse(["steps=2", "other=3", "deep.key=4"], Settings, passthrough=True)
    assert got.steps == 2 and rest == ["other=3", "deep.key=4"]


def test_range_and_choice_checks():
    cli.at_least(Settings(steps=1), 1, ("steps",))
    with pytest.raises(cli.UserError, match="steps must be >= 2, got 1"):
        cli.at_least(Settings(steps=1), 2, ("steps",))
    with pytest.raises(cli.UserError, match="unknown color 'red'; valid: blue, green"):
        cli.one_of("color", "red", ("blue", "green"))


def test_report_prints_one_json_line_and_answers_with_the_exit_status(capsys):
    assert cli.report(lambda: {"runs": 2, "failed": []}) == 0
    assert json.loads(capsys.readouterr().out) == {"runs": 2, "failed": []}
    assert cli.report(lambda: {"runs": 2, "failed": ["a-s0"]}) == 1  # the report still printed
    assert json.loads(capsys.readouterr().out)["failed"] == ["a-s0"]

    def mistaken():
        raise cli.UserError("give logdir=<run directory>")

    def disk_full():
        raise OSError("no space left")

    assert cli.report(mistaken) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == "error: give logdir=<run directory>\n"
    assert cli.report(disk_full, errors=(OSError,)) == 2
    assert capsys.readouterr().err == "error: no space left\n"
    with pytest.raises(OSError):  # anything else is a bug, and keeps its traceback
        cli.report(disk_full)
