"""Running the ``logogeo`` console script in this process, for tests of exit codes and messages."""

from __future__ import annotations

import pytest

from eval.cli import main


def run_cli(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    """``logogeo ARGS`` through :func:`eval.cli.main`: ``(exit code, stdout, stderr)``."""
    with pytest.raises(SystemExit) as exc:
        main([str(a) for a in args])
    got = capsys.readouterr()
    return int(exc.value.code or 0), got.out, got.err


def usage_error(capsys: pytest.CaptureFixture[str], *args: object, match: str) -> str:
    """Assert ``logogeo ARGS`` is a usage error: exit 2, one line without a traceback, naming ``match``."""
    code, out, err = run_cli(capsys, *args)
    text = (out + err).strip()
    assert code == 2, text
    assert "Traceback" not in text and len(text.splitlines()) == 1, text
    assert match in text, text
    return text
