"""The streaming commands take real-time threads by default where the system permits it, silently where
it does not; a priority asked for on the command line and not permitted is said in one line."""

import os
import shutil
import subprocess
import sys

import pytest

from poda_hw.cli import build_parser
from poda_hw.cli._bridge import AUTO_REALTIME


@pytest.mark.parametrize("cmd", [["walk", "servo_quadruped"], ["drive", "servo_quadruped"],
                                 ["studio", "servo_quadruped"], ["replay", "x.npz"]])
def test_a_rig_streams_real_time_unless_told_otherwise(cmd):
    args = build_parser().parse_args([*cmd, "--rig", "dxl_quadruped"])
    assert (args.realtime, args.realtime_asked) == (AUTO_REALTIME, False)
    args = build_parser().parse_args([*cmd, "--rig", "dxl_quadruped", "--realtime", "0"])
    assert (args.realtime, args.realtime_asked) == (0, True)


@pytest.mark.skipif(shutil.which("setpriv") is None or os.geteuid() != 0,
                    reason="needs setpriv and root to take CAP_SYS_NICE away from a child")
def test_without_permission_the_default_says_nothing_and_an_asked_priority_one_line():
    probe = ("import sys; from poda_hw.cli._bridge import check_realtime\n"
             "check_realtime(10, asked=False); print('--', file=sys.stderr); check_realtime(10, asked=True)")
    out = subprocess.run(["setpriv", "--bounding-set", "-sys_nice", "--inh-caps", "-sys_nice",
                          sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    default, asked = out.stderr.split("--\n")
    assert default == ""
    assert asked.count("\n") == 1 and "--realtime 10: real-time scheduling is not permitted here" in asked
