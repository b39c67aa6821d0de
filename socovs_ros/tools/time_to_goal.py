"""socovs-compare --time-to-goal: how long SOCO and IBVS take to reach the goal under the same limits.

Every case runs in the simulator (the ServoSession of the node) under the controller node's default
velocity limits (3.23), with SOCO at each λ of LAMBDAS and IBVS at each gain of GAINS = 1 − λ (the
matched rate: both remove the same fraction of the error per tick). The table gives, per case, the time
to goal at the matched shipped rate and at each method's best setting, and the ratio of the two bests.
A run counts when it converged; one that converged outside the image bounds (3.22) is marked.

The shipped settings (`shipped`): the real arm's parameters file, config/crs_a255.yaml, on the A255
tasks, with the file's rate, limits, bounds and convergence_time_constant, the true arm's drives as
config/mock_demo.yaml's mock models them (a first-order velocity loop saturating at the joint limits
file's accelerations): SOCO as shipped against IBVS at each gain of GAINS (τ = 0: the gain per tick).
"""
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, List, Optional

import yaml

#: the controller node's default velocity limits (core.schema): m/s and rad/s per axis
LIMITS = (0.05, 0.5)
LAMBDAS = (0.99, 0.95, 0.9, 0.8, 0.6, 0.4, 0.2)
GAINS = tuple(round(1.0 - lam, 6) for lam in LAMBDAS)
#: the rate the comparison at a matched rate uses: λ = 0.9, gain 0.1 per tick
MATCHED = 0.9
CONFIG = Path(__file__).resolve().parents[2] / 'config'
#: the real arm's parameters file and the tasks it is for
SHIPPED = ('crs_a255.yaml',
           ('a255_exp1_translation', 'a255_exp2_pitch', 'a255_exp3_rot60', 'a255_border_rot90'))


@dataclass(frozen=True)
class Run:
    """One method at one setting on one case."""

    status: str
    seconds: float           # time to goal (ticks × Δt); NaN unless converged
    inside: Optional[bool]   # the image bounds held (None: the case has none)

    @property
    def converged(self) -> bool:
        return self.status == 'converged'


def run(case: Path, method: str, rate: float) -> Run:
    """The case with `method` at per-tick rate `rate` (λ for SOCO, the gain for IBVS), under LIMITS."""
    key = 'lambda' if method == 'soco' else 'gain'
    return simulated(case, [f'controller.method={method}', f'controller.{key}={rate}',
                            f'controller.linear_velocity_limit={LIMITS[0]}',
                            f'controller.angular_velocity_limit={LIMITS[1]}'])


def simulated(case: Path, overrides: List[str]) -> Run:
    """The case with these scenario overrides, in the simulator."""
    from socovs_ros.core.scenario import load_scenario
    from socovs_ros.tools.sim_cli import simulate
    scenario = load_scenario(case, overrides)
    m = simulate(scenario).metrics
    seconds = m['steps'] * scenario.dt if m['status'] == 'converged' else float('nan')
    inside = None if m['visibility_violated'] is None else not m['visibility_violated']
    return Run(m['status'], seconds, inside)


def study(cases: List[Path], progress: Callable[[str], None] = lambda line: None,
          lambdas=LAMBDAS) -> Dict[str, dict]:
    """case name -> {'soco': {λ: Run}, 'ibvs': {gain: Run}} (gain = 1 − λ, for each λ of `lambdas`)."""
    table = {}
    for case in cases:
        runs = table[case.stem] = {'soco': {lam: run(case, 'soco', lam) for lam in lambdas},
                                   'ibvs': {round(1.0 - lam, 6): run(case, 'ibvs', round(1.0 - lam, 6))
                                            for lam in lambdas}}
        progress(f'{case.stem}: SOCO {_cell(_best_run(runs["soco"]))}, IBVS {_cell(_best_run(runs["ibvs"]))}')
    return table


def file_settings(path: Path) -> List[str]:
    """A parameters file's controller parameters that a scenario takes (core.scenario.CONTROLLER_KEYS,
    the same names), from its /** and visual_servo_controller sections, as scenario overrides."""
    data = yaml.safe_load(path.read_text())
    values = {**data.get('/**', {}).get('ros__parameters', {}),
              **data.get('visual_servo_controller', {}).get('ros__parameters', {})}
    return _controller_overrides({key: value for key, value in values.items() if key != 'method'})


def drive_settings() -> List[str]:
    """The true arm's drives of config/mock_demo.yaml's mock (NOMINAL values), as scenario overrides."""
    mock = yaml.safe_load((CONFIG / 'mock_demo.yaml').read_text())['mock_camera_robot']['ros__parameters']
    limits = CONFIG / 'ros2_control' / f'{mock["joint_limits_file"]}.yaml'
    return [f'robot.joint_limits={limits}', f'robot.time_constant_s={mock["time_constant_s"]}',
            'robot.saturate_acceleration=true']


def scenario_law(path: Path) -> List[str]:
    """The case's own controller parameters that `make demo` passes over the parameters file
    (tools.loop_parameters.scenario_parameters: bounds, limits, thresholds, law), as overrides."""
    from socovs_ros.core.scenario import load_scenario
    from socovs_ros.tools.loop_parameters import scenario_parameters
    return _controller_overrides(scenario_parameters(load_scenario(path)))


def _controller_overrides(values: dict) -> List[str]:
    """Scenario overrides `controller.KEY=VALUE` of the node parameters a scenario takes
    (core.scenario.CONTROLLER_KEYS); the others are left out."""
    from socovs_ros.core.scenario import CONTROLLER_KEYS
    return [f'controller.{key}={json.dumps(value)}' for key, value in values.items()
            if key in CONTROLLER_KEYS]


def shipped(progress: Callable[[str], None] = lambda line: None, gains=GAINS, cases=SHIPPED[1],
            parameters_file: str = SHIPPED[0], demo: bool = False) -> Dict[str, dict]:
    """case -> {'soco': Run of SOCO as the parameters file (in config/) sets it, 'ibvs': {gain: Run}}
    under the file's limits and the drives; `demo`: with the case's own law over the file's, as
    `make demo` runs it."""
    settings = file_settings(CONFIG / parameters_file) + drive_settings()
    table = {}
    for case in cases:
        path = CONFIG / 'cases' / f'{case}.yaml'
        settings_of_case = settings + (scenario_law(path) if demo else [])
        table[case] = {'soco': simulated(path, settings_of_case + ['controller.method=soco']),
                       'ibvs': {g: simulated(path, settings_of_case + [
                           'controller.method=ibvs', 'controller.convergence_time_constant=0.0',
                           f'controller.gain={g}']) for g in gains}}
        progress(f'{case} as shipped: SOCO {_cell(table[case]["soco"])}, '
                 f'IBVS {_cell(_best_run(table[case]["ibvs"]))}')
    return table


def best(runs: Dict[float, Run]) -> Optional[tuple]:
    """(setting, Run) of the fastest converged run, or None when none converged."""
    done = [(r.seconds, setting) for setting, r in runs.items() if r.converged]
    return None if not done else (min(done)[1], runs[min(done)[1]])


def _best_run(runs: Dict[float, Run]) -> Optional[Run]:
    found = best(runs)
    return None if found is None else found[1]


def _cell(run_: Optional[Run]) -> str:
    if run_ is None:
        return '–'
    if not run_.converged:
        return run_.status
    return f'{run_.seconds:.1f} s' + (' †' if run_.inside is False else '')


def markdown(table: Dict[str, dict], machine: str, shipped_table: Optional[Dict[str, dict]] = None) -> str:
    """The doc: the table (and the shipped settings' table) and how to rerun it."""
    settings = ', '.join(f'{v:g}' for v in LAMBDAS)
    lines = ['# Time to goal: SOCO against IBVS under the same limits', '',
             f'`socovs-compare --time-to-goal` on {machine}. Every case in the simulator under the',
             f"node's default velocity limits ({LIMITS[0]:g} m/s, {LIMITS[1]:g} rad/s per axis, (3.23));",
             f'SOCO at λ in {settings}, IBVS at the gain 1 − λ (the same fraction of the error per',
             f'tick). "Matched": λ = {MATCHED:g} against gain {1.0 - MATCHED:g}. "Best": the fastest',
             'converged setting of each. † converged, but the points left the image bounds (3.22) on the '
             'way.',
             '', '| case | matched SOCO | matched IBVS | best SOCO (λ) | best IBVS (gain) | '
             'best SOCO / best IBVS |',
             '|---|---|---|---|---|---|']
    lines += [_row(name, runs) for name, runs in table.items()]
    return '\n'.join(lines + ([] if shipped_table is None else _shipped_lines(shipped_table))) + '\n'


def _shipped_lines(table: Dict[str, dict]) -> List[str]:
    values = yaml.safe_load((CONFIG / SHIPPED[0]).read_text())
    shared = values['/**']['ros__parameters']
    tau = values['visual_servo_controller']['ros__parameters']['convergence_time_constant']
    lines = ['', f'## As shipped: config/{SHIPPED[0]}', '',
             f"SOCO at the file's settings (rate_hz {shared['rate_hz']:g}, convergence_time_constant "
             f"{tau:g} s, {shared['linear_velocity_limit']:g} m/s and {shared['angular_velocity_limit']:g} "
             "rad/s, its image bounds, margins and thresholds), the true arm's drives as "
             "config/mock_demo.yaml's mock models them (NOMINAL); IBVS in the same file at each gain of "
             f"{', '.join(f'{g:g}' for g in GAINS)} per tick.", '',
             '| case | SOCO as shipped | best IBVS (gain) | SOCO / best IBVS |', '|---|---|---|---|']
    for name, runs in table.items():
        soco, ibvs = runs['soco'], best(runs['ibvs'])
        ratio = f'{soco.seconds / ibvs[1].seconds:.2f}' if soco.converged and ibvs else '–'
        fastest = f'{_cell(ibvs[1])} ({ibvs[0]:g})' if ibvs else 'none converged'
        lines.append(f'| {name} | {_cell(soco)} | {fastest} | {ratio} |')
    return lines


def _row(name: str, runs: dict) -> str:
    soco, ibvs = best(runs['soco']), best(runs['ibvs'])
    ratio = f'{soco[1].seconds / ibvs[1].seconds:.2f}' if soco and ibvs else '–'
    cells = [_cell(runs['soco'].get(MATCHED)), _cell(runs['ibvs'].get(round(1.0 - MATCHED, 6))),
             f'{_cell(soco[1])} ({soco[0]:g})' if soco else 'none converged',
             f'{_cell(ibvs[1])} ({ibvs[0]:g})' if ibvs else 'none converged', ratio]
    return f'| {name} | ' + ' | '.join(cells) + ' |'
