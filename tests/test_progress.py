"""The progress of a run: a bar on a terminal, plain lines in a log."""
import pytest

import test_cli

cli = test_cli.cli
small_mesh = test_cli.small_mesh   # the module-scoped 2k procedural mesh fixture


def test_progress_in_a_log_is_lines_not_a_redrawn_bar(capsys, quiet_stderr_run):
    """Where stderr is a file (a batch's log) the progress is a line per tenth of the
    steps, with the time left, and no carriage return; a short run prints none."""
    from taichi_diaphragm.runner import _LogProgress

    bar = _LogProgress(100, "simulating", every_s=0.0)
    for _ in range(20):
        bar.update(5)
    bar.close()
    lines = capsys.readouterr().err.splitlines()
    assert [line.split(":")[2].split()[0] for line in lines] == [
        f"{p}%" for p in range(10, 100, 10)], lines
    assert "(50/100 steps," in lines[4] and "s left)" in lines[4]
    # the share printed is the share done, not the tenth it passed: at 290 of 1600
    # steps it said 10%
    bar = _LogProgress(1600, "simulating", every_s=0.0)
    for _ in range(5):
        bar.update(290)
    said = [line.split(":")[2].split()[:2] for line in capsys.readouterr().err.splitlines()]
    assert said == [["18%", "(290/1600"], ["36%", "(580/1600"], ["54%", "(870/1600"],
                    ["72%", "(1160/1600"], ["90%", "(1450/1600"]], said
    assert "\r" not in quiet_stderr_run and "simulating" not in quiet_stderr_run


@pytest.fixture(scope="module")
def quiet_stderr_run(tmp_path_factory, small_mesh):
    """The stderr of a short run with its progress on, into a pipe."""
    out = tmp_path_factory.mktemp("run") / "quiet"
    r = cli("run", "--mesh", small_mesh, "--arch", "cpu", "--steps", 40, "--no-frames",
            "--out", out)
    assert r.returncode == 0, r.stderr
    return r.stderr


def test_a_terminal_without_a_width_gets_the_lines(monkeypatch):
    """Under a pty that reports 0 columns (``script -c`` with no size) tqdm's bar drew
    nothing at all: a 15 s run showed an empty line. Such a terminal gets the lines; one
    with a width, the bar."""
    import fcntl
    import os
    import pty
    import struct
    import termios

    from taichi_diaphragm import runner

    master, slave = pty.openpty()   # a new pty has no size: 0 rows, 0 columns
    try:
        with open(slave, "w", closefd=False) as tty:
            monkeypatch.setattr(runner.sys, "stderr", tty)
            assert tty.isatty() and os.get_terminal_size(slave).columns == 0
            assert isinstance(runner.progress_bar(10, True), runner._LogProgress)
            fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
            bar = runner.progress_bar(10, True)
            assert not isinstance(bar, runner._LogProgress)
            bar.close()
    finally:
        os.close(master)
        os.close(slave)
