"""The /proc reader: command lines and process trees, on processes this test starts itself."""

from __future__ import annotations

import os
import subprocess
import sys

from bnash.runtime import procfs


def test_a_grandchild_is_found_below_its_root_with_its_command_line() -> None:
    # A child shell that starts a sleeping grandchild: both must be found below this process.
    child = subprocess.Popen(["sh", "-c", f"{sys.executable} -c 'import time; time.sleep(30)' & wait"])
    try:
        for _ in range(100):
            below = procfs.with_descendants({os.getpid()}) - {os.getpid()}
            grandchildren = [p for p in below if p != child.pid and "time.sleep(30)" in procfs.cmdline(p)]
            if grandchildren:
                break
            subprocess.run(["sleep", "0.05"])
        assert child.pid in below and grandchildren
        assert child.pid not in procfs.with_descendants({grandchildren[0]})  # below, never above
    finally:
        subprocess.run(["pkill", "-P", str(child.pid)])
        child.kill()
        child.wait()
    assert procfs.cmdline(child.pid) == ""  # gone: nothing to read


def test_a_process_trees_cpu_time_counts_its_children() -> None:
    # A child that spins for about 0.3 s of CPU: the tree's CPU time grows by about that much.
    before = procfs.tree_cpu_s(os.getpid())
    child = subprocess.Popen([sys.executable, "-c", "import time\nend = time.process_time() + 0.3\n"
                              "while time.process_time() < end: pass\ntime.sleep(30)"])
    try:
        for _ in range(200):
            if procfs.tree_cpu_s(child.pid) >= 0.3:
                break
            subprocess.run(["sleep", "0.05"])
        assert procfs.tree_cpu_s(child.pid) >= 0.3
        assert procfs.tree_cpu_s(os.getpid()) - before >= 0.3
    finally:
        child.kill()
        child.wait()
    assert procfs.tree_cpu_s(child.pid) == 0.0  # gone
