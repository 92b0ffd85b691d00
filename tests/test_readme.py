"""The README's first screen and its test command, which CI runs as written."""

import re

from cli_process import ROOT

README = (ROOT / "README.md").read_text()


def test_the_first_screen_says_what_it_is_the_pythons_the_two_commands_gym_make_and_a_picture():
    screen = "\n".join(README.splitlines()[:40])
    assert "Python 3.11, 3.12 and 3.13" in screen
    commands = re.findall(r"```bash\n(.+?)\n```", screen)
    assert len(commands) == 2 and all("\n" not in c for c in commands)  # one line each
    assert commands[0].endswith("twsbr tune --algo mcs --controller sfsmc --seed 0")
    assert commands[1].endswith("python -m pytest -q -n 2")
    assert 'gym.make("TWSBR-v0"' in screen and "import twsbr_gym" in screen
    picture = re.search(r"!\[[^\]]+\]\(([^)]+)\)", screen)
    assert picture and (ROOT / picture[1]).is_file()
    before = screen[: screen.index("```")]
    assert len(re.findall(r"[.!?](?:\s|$)", before.split("Python 3.11")[0])) <= 2  # what it is, in two sentences


def test_ci_installs_and_checks_with_the_readmes_own_test_command():
    command = re.findall(r"```bash\n(.+?)\n```", README)[1]
    steps = [s.strip() for s in command.split("&&")]
    ci = (ROOT / ".ci" / "run").read_text()
    install = next(s for s in steps if "pip install" in s)
    assert install.replace(".venv/bin/pip install", ".venv/bin/pip install -q") in ci
    lines = [line.replace(" -q", "") for line in ci.splitlines()]
    for step in steps:
        if step.startswith(".venv/bin/") and "pip install" not in step:
            assert any(step.replace(" -q", "") in line for line in lines), step  # the step itself, options and all


def test_every_pin_is_for_the_supported_pythons_so_an_older_one_meets_pips_own_message():
    """A pin without the marker makes pip on Python 3.10 report a conflict with that pin (numpy's,
    say) instead of "requires a different Python"."""
    pins = [line for line in (ROOT / "constraints.txt").read_text().splitlines() if line and not line.startswith("#")]
    assert len(pins) > 50 and all("==" in p for p in pins)
    assert [p for p in pins if not p.endswith('; python_version >= "3.11"')] == []
    requires = re.search(r'^requires-python = "(.+)"$', (ROOT / "pyproject.toml").read_text(), flags=re.M)[1]
    assert requires == ">=3.11"


def test_the_readmes_evaluate_command_runs(tmp_path, capsys, monkeypatch):
    """The section "Your controller on the suite" as written, on 8 draws instead of 1,000."""
    import json

    from twsbr_gym.cli.main import main

    (line,) = [x for x in README.splitlines() if x.startswith("twsbr evaluate ")]
    argv = line.split()[1:]
    assert "1000" in argv
    argv[argv.index("1000")] = "8"
    monkeypatch.chdir(ROOT)
    assert main([*argv, "--chunk", "8", "--out", str(tmp_path / "ev"), "--json"]) == 0
    policies = json.loads(capsys.readouterr().out)["summary"]["policies"]
    assert len(policies) == 2 and all(0.0 <= p["fall_rate"] <= 1.0 for p in policies.values())
