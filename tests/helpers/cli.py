"""Run a console command as a user meets it and read its one-line error (``<command>: error: ...``, exit 2)."""

import os
import subprocess
import sys

import pytest

ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}


def run_module(module: str, *args: str, timeout: int = 300) -> subprocess.CompletedProcess:
    """``python -m lerobot_contactguard.scripts.<module> ARGS`` in a subprocess."""
    cmd = [sys.executable, "-m", f"lerobot_contactguard.scripts.{module}", *map(str, args)]
    return subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=timeout, check=False)


def error_line(stderr: str, prog: str, returncode: int | None = 2) -> str:
    """The single ``<prog>: error: ...`` line of ``stderr`` (and no traceback); its message."""
    assert "Traceback" not in stderr, stderr[-3000:]
    lines = [line for line in stderr.splitlines() if line.startswith(f"{prog}: error: ")]
    assert len(lines) == 1, stderr[-3000:]
    return lines[0].removeprefix(f"{prog}: error: ")


def command_error(result: subprocess.CompletedProcess, prog: str) -> str:
    """A finished subprocess failed with exit code 2 and one error line; its message."""
    assert result.returncode == 2, (result.returncode, result.stderr[-3000:])
    return error_line(result.stderr, prog)


def main_error(main, argv: list[str], capsys, prog: str) -> str:
    """``main(argv)`` in this process exits with code 2 and one error line on stderr; its message."""
    with pytest.raises(SystemExit) as info:
        main(list(map(str, argv)))
    assert info.value.code == 2
    return error_line(capsys.readouterr().err, prog)
