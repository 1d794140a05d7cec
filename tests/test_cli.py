import subprocess
import sys

from app.cli import main


def test_version_is_printed(capsys):
    try:
        main(["--version"])
    except SystemExit as exc:
        assert exc.code == 0
    assert "magbench 0.1.0" in capsys.readouterr().out


def test_no_command_prints_help_and_exits_2():
    proc = subprocess.run([sys.executable, "-m", "app.cli"], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "usage: magbench" in proc.stdout
