"""socovs-sim as a user runs it: summary, JSON metrics, plots; one-line errors with exit status 2."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from socovs_ros.core.metrics import METRIC_KEYS

ROOT = Path(__file__).resolve().parents[1]
CASE = ROOT / 'config' / 'cases' / 'exp1_translation.yaml'


def sim(*args, cwd=ROOT):
    """Run the installed console script when there is one, else the module."""
    script = Path(sys.executable).with_name('socovs-sim')
    command = [str(script)] if script.exists() else [sys.executable, '-m', 'socovs_ros.tools.sim_cli']
    return subprocess.run(command + [str(a) for a in args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


def test_run_writes_metrics_json_and_the_figure(tmp_path):
    out = tmp_path / 'metrics.json'
    result = sim(CASE, '--method', 'ibvs', '--set', 'controller.gain=0.1', '--json', out,
                 '--plot', tmp_path / 'fig')
    assert result.returncode == 0, result.stderr
    assert 'exp1_translation [ibvs]: converged' in result.stdout
    metrics = json.loads(out.read_text())
    assert set(METRIC_KEYS) | {'status', 'steps', 'alpha', 'solve_time_us_median', 'solve_time_us_p99'} \
        <= set(metrics)
    assert metrics['status'] == 'converged' and metrics['method'] == 'ibvs'
    assert metrics['final_feature_error_px'] <= 0.5
    pngs = list((tmp_path / 'fig').glob('*.png'))
    assert len(pngs) == 1 and pngs[0].read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert result.stderr == ''


def test_soco_reports_its_alpha_and_a_run_that_does_not_converge_exits_1(tmp_path):
    out = tmp_path / 'm.json'
    result = sim(CASE, '--set', 'max_steps=5', '--json', out)
    assert result.returncode == 1
    metrics = json.loads(out.read_text())
    assert (metrics['status'], metrics['steps'], metrics['method']) == ('max_steps', 5, 'soco')
    assert metrics['alpha'] > 0


def one_line_error(result, *words):
    assert result.returncode == 2
    assert 'Traceback' not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    for word in words:
        assert word in lines[0]


def test_malformed_file_is_one_line_exit_2(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text(CASE.read_text().replace('lambda: 0.975', 'lambda: 1.5'))
    one_line_error(sim(bad), 'controller.lambda')


@pytest.mark.parametrize('args, words', [
    (('--method', 'magic'), ('--method',)),
    (('--set', 'controller.lambda'), ('key=value',)),
    (('--set', 'colour=red'), ('colour',)),
    (('--frobnicate',), ('--frobnicate',)),
])
def test_bad_arguments_are_one_line_exit_2(args, words):
    one_line_error(sim(CASE, *args), *words)


def test_missing_file_is_one_line_exit_2(tmp_path):
    one_line_error(sim(tmp_path / 'nope.yaml'), 'nope.yaml')
