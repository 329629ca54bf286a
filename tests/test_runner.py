"""The experiment runner's subprocesses end with it: a ``kill`` of ``reproduce`` leaves no fit behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")


@pytest.mark.slow  # a kill test in a subprocess that imports Lightning (about 8 s): the whole suite only
def test_a_terminated_runner_ends_its_subprocess_before_it_exits(tmp_path):
    """SIGTERM to the runner ends the command it runs (here a stand-in that sleeps), so that no orphaned fit goes
    on writing into the run folder that a rerun resumes in; the runner exits as a terminated process would."""
    pidfile = tmp_path / "child.pid"
    child_code = (f"import os, time; open({str(pidfile) + '.tmp'!r}, 'w').write(str(os.getpid())); "
                  f"os.replace({str(pidfile) + '.tmp'!r}, {str(pidfile)!r}); time.sleep(120)")
    script = (f"import sys\nfrom pathlib import Path\nfrom graphmatic_pl.experiments import runner\n"
              f"runner._command = lambda args: [sys.executable, '-c', {child_code!r}]\n"
              f"runner._run(['fit'], Path({str(tmp_path / 'log.txt')!r}))\n")
    parent = subprocess.Popen([sys.executable, "-c", script])
    try:
        deadline = time.monotonic() + 120
        while not pidfile.exists():
            assert parent.poll() is None and time.monotonic() < deadline, "the stand-in never started"
            time.sleep(0.05)
        child = int(pidfile.read_text())
        parent.terminate()
        assert parent.wait(timeout=60) == 128 + signal.SIGTERM
        with pytest.raises(ProcessLookupError):
            os.kill(child, 0)  # ended and reaped by the runner, not orphaned
    finally:
        parent.kill()
        if pidfile.exists():
            try:
                os.kill(int(pidfile.read_text()), signal.SIGKILL)
            except ProcessLookupError:
                pass
