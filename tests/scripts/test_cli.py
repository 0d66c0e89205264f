"""Every console command (issue 13, case 14): a bad flag is one line ``<command>: error: ...`` on stderr and
exit code 2, never draccus's 40-line "Couldn't instantiate class" traceback; Ctrl-C is exit code 130."""

import importlib
import io
import logging
import signal
import subprocess
import sys
import time
import tomllib

import pytest
from helpers.cli import ENV, command_error, main_error, run_module
from helpers.paths import REPO_ROOT

from lerobot_contactguard.scripts.cli import cli_main


@pytest.mark.parametrize(
    ("module", "prog", "flags", "message"),
    [
        ("contactguard_sim", "contactguard-sim", ["--workers=0"], "workers=0 is out of range"),
        ("contactguard_attempts", "contactguard-attempts", ["--output=a.txt"], "--output must end in .json"),
        ("contactguard_fit", "contactguard-fit", ["--batch_size=1"], "needs --world_model=DIR"),
        ("contactguard_compose", "contactguard-compose", ["--abort=explode"], "`abort` must be one of"),
        (
            "contactguard_compose",
            "contactguard-compose",
            ["--base_policy.path=/nonexistent"],
            "--base_policy.path",
        ),
        ("contactguard_demo", "contactguard-demo", ["--redo=[bogus]"], "redo names unknown steps ['bogus']"),
        (
            "contactguard_attempts",
            "contactguard-attempts",
            ["--k_pre=abc"],
            "Couldn't parse 'abc' into an int",
        ),
    ],
)
def test_a_bad_flag_is_one_line_and_exit_code_2(tmp_path, module, prog, flags, message):
    result = run_module(module, *flags)
    assert message in command_error(result, prog)
    assert "ParsingError" not in result.stderr and "Couldn't instantiate" not in result.stderr


CONSOLE_SCRIPTS = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"]["scripts"]


@pytest.mark.parametrize(("prog", "entry_point"), sorted(CONSOLE_SCRIPTS.items()))
def test_every_console_script_is_wrapped_by_cli_main(prog, entry_point, capsys):
    """Each [project.scripts] entry point is cli_main's wrapper under its own name and takes ``argv``: a
    config file that does not exist is one error line and exit code 2, in this process."""
    module, _, name = entry_point.partition(":")
    main = getattr(importlib.import_module(module), name)
    assert getattr(main, "cli_prog", None) == prog
    missing = "/nonexistent/flags.json"
    assert missing in main_error(main, [f"--config_path={missing}"], capsys, prog)


@pytest.mark.parametrize(("prog", "entry_point"), sorted(CONSOLE_SCRIPTS.items()))
def test_every_console_script_logs_to_the_stderr_it_runs_with(prog, entry_point, capsys):
    """A command run after another in one process (a notebook, a test session) logs to its own stderr: the
    handler an earlier command left on a stream that is gone is replaced, not kept (logging.basicConfig's
    default), so its lines neither vanish nor end as "--- Logging error ---" tracebacks."""
    gone = io.StringIO()
    gone.close()
    logging.basicConfig(stream=gone, level=logging.WARNING, force=True)  # an earlier command's handler
    module, _, name = entry_point.partition(":")
    main = getattr(importlib.import_module(module), name)
    main_error(main, ["--config_path=/nonexistent/flags.json"], capsys, prog)
    logging.getLogger("lerobot_contactguard.anything").info("a line logged after %s", prog)
    err = capsys.readouterr().err
    assert f"a line logged after {prog}" in err and "Logging error" not in err, err[-2000:]


def test_user_errors_exit_2_interrupts_130_and_bugs_keep_their_traceback(capsys):
    @cli_main("cmd")
    def bad(error):
        raise error

    for error, code, line in [
        (ValueError("k_pre=40 >= horizon=10"), 2, "cmd: error: k_pre=40 >= horizon=10"),
        (KeyError("guard.json lacks 'tau'"), 2, "cmd: error: guard.json lacks 'tau'"),
        (FileExistsError("out exists"), 2, "cmd: error: out exists"),
        (KeyboardInterrupt(), 130, "cmd: interrupted: stopped by the user (Ctrl-C)"),
    ]:
        with pytest.raises(SystemExit) as info:
            bad(error)
        assert info.value.code == code
        assert capsys.readouterr().err.strip() == line
    with pytest.raises(ZeroDivisionError):
        bad(ZeroDivisionError("a bug"))


def test_sigterm_ends_a_command_with_exit_code_130():
    code = (
        "import time\nfrom lerobot_contactguard.scripts.cli import cli_main\n"
        "@cli_main('cmd')\ndef main():\n    print('ready', flush=True)\n    time.sleep(60)\nmain()\n"
    )
    process = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV
    )
    assert process.stdout.readline().strip() == "ready"
    time.sleep(0.2)
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=30)
    assert process.returncode == 130 and err.strip() == "cmd: interrupted: signal SIGTERM"
