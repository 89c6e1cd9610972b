"""One help for every command: ``rlformulate --help`` and each subcommand's help say what it does, with an example
that the parser accepts; ``rlformulate --version`` prints the installed version."""

import importlib.metadata
import shlex
import subprocess
import sys

import pytest

from rlformulate.cli import COMMANDS, _parser


def _subparsers():
    parser = _parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return parser, action.choices


def test_the_top_level_help_names_every_command_and_shows_examples():
    parser, commands = _subparsers()
    text = parser.format_help()
    assert set(commands) == set(COMMANDS)
    for name, (summary, _, _) in COMMANDS.items():
        assert f"    {name} " in text, name
    assert "examples:" in text and "rlformulate run configs/lunarlander/state_space.quick.yaml" in text
    assert "exit codes: 0 every candidate finished" in text
    assert "offline agent" in text and "off-policy evaluation" in text  # what the tool does


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_each_command_says_what_it_does_with_an_example_the_parser_accepts(name):
    _, commands = _subparsers()
    summary, description, example = COMMANDS[name]
    text = commands[name].format_help()
    assert description.splitlines()[0] in text  # not re-wrapped: RawDescriptionHelpFormatter
    assert f"example:\n  {example}" in text
    words = shlex.split(example)
    assert words[:2] == ["rlformulate", name]
    args = _parser().parse_args(words[1:])  # the example is a valid command line
    assert args.command == name
    positionals = [a for a in commands[name]._actions if not a.option_strings]
    assert all(a.help for a in positionals), name  # every positional says what it is


def test_version_prints_the_installed_version():
    proc = subprocess.run([sys.executable, "-m", "rlformulate.cli", "--version"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"rlformulate {importlib.metadata.version('rlformulate')}"


def test_help_exits_0_and_a_missing_command_exits_2():
    ok = subprocess.run([sys.executable, "-m", "rlformulate.cli", "--help"], capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0 and "usage: rlformulate" in ok.stdout
    missing = subprocess.run([sys.executable, "-m", "rlformulate.cli"], capture_output=True, text=True, timeout=120)
    assert missing.returncode == 2 and "COMMAND" in missing.stderr
