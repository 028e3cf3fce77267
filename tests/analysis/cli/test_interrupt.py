"""Ctrl-C stops a long Monte Carlo run: exit code 130 and "interrupted", as `cbm sweep` does."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest


@pytest.mark.slow
@pytest.mark.skipif(os.name != "posix", reason="SIGINT delivery as on a terminal")
def test_ctrl_c_interrupts_monte_carlo():
    cmd = [sys.executable, "-c", "from analysis.cli.app import main; main()", "evaluate", "--method", "mc",
           "--cycles", "1000000000", "-p", "rtf", "--format", "json"]
    # a shell's background job (`pytest ... &`) ignores SIGINT, and Python keeps an ignored SIGINT ignored:
    # restore the default in the child, as a terminal's foreground command has it
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        time.sleep(8)  # imports, the compiled kernels (cached), then well inside the 1e9 cycles
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)  # one batch of chunks (~0.3 s) at most, plus shutdown
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "error: interrupted"
