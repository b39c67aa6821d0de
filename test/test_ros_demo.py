"""socovs-demo (`make demo`): runs the loop to convergence, writes figures and summaries, cleans up."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

DEMO = str(Path(sys.executable).parent / 'socovs-demo')
CASES = Path(__file__).resolve().parents[1] / 'config' / 'cases'


def node_processes_using(marker: str):
    """PIDs of live processes whose command line mentions `marker`."""
    pids = []
    for entry in Path('/proc').iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / 'cmdline').read_bytes().replace(b'\0', b' ').decode(errors='replace')
            except OSError:
                continue
            if marker in cmdline and 'socovs-demo' not in cmdline:
                pids.append(int(entry.name))
    return pids


@pytest.mark.parametrize('args, message', [
    (['--case', 'no_such_case'], "scenario 'no_such_case': no such file"),
    (['--method', 'mpc'], "argument --method: invalid choice: 'mpc'"),
    (['-p', 'lambda=0.9'], 'expected NAME:=VALUE'),
])
def test_bad_arguments_exit_2_with_one_line(args, message):
    result = subprocess.run([DEMO, *args], capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1, result.stderr


def test_demo_converges_and_writes_figures_and_summaries(tmp_path):
    out = tmp_path / 'out'
    command = [DEMO, '--case', 'case1_general', '--out', str(out), '--timeout', '40',
               '-p', 'convergence_time_constant:=1.0']
    result = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    summary = json.loads((out / 'case1_general_soco_ros.json').read_text())
    assert summary['status'] == 'converged' and summary['method'] == 'soco'
    assert summary['final_feature_error_px'] < 1.0 and summary['controller_ticks'] > 100
    assert (out / 'case1_general_soco_ros.md').read_text().startswith('# case1_general_soco_ros')
    assert list(out.glob('*.png'))
    assert 'converged' in result.stdout and 'wrote' in result.stdout
    assert 'tick' in result.stderr    # progress every few seconds


def test_demo_stops_its_nodes_on_ctrl_c(tmp_path):
    scenario = tmp_path / 'marked_case.yaml'   # a unique path on the nodes' command lines
    shutil.copy(CASES / 'case1_general.yaml', scenario)
    demo = subprocess.Popen([DEMO, '--case', str(scenario), '--out', str(tmp_path / 'out')],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        while len(node_processes_using(str(scenario))) < 3 and time.monotonic() < deadline:
            time.sleep(0.2)
        assert len(node_processes_using(str(scenario))) == 3
        time.sleep(2.0)
        demo.send_signal(signal.SIGINT)
        _, stderr = demo.communicate(timeout=30)
    finally:
        if demo.poll() is None:
            demo.kill()
        for pid in node_processes_using(str(scenario)):
            os.kill(pid, signal.SIGKILL)
    assert demo.returncode == 130 and 'interrupted' in stderr
    assert node_processes_using(str(scenario)) == []
