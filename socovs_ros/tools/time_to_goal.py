"""socovs-compare --time-to-goal: how long SOCO and IBVS take to reach the goal under the same limits.

Every case runs in the simulator (the ServoSession of the node) under the controller node's default
velocity limits (3.23), with SOCO at each λ of LAMBDAS and IBVS at each gain of GAINS = 1 − λ (the
matched rate: both remove the same fraction of the error per tick). The table gives, per case, the time
to goal at the matched shipped rate and at each method's best setting, and the ratio of the two bests.
A run counts when it converged; one that converged outside the image bounds (3.22) is marked.
"""
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, List, Optional

#: the controller node's default velocity limits (core.schema): m/s and rad/s per axis
LIMITS = (0.05, 0.5)
LAMBDAS = (0.99, 0.95, 0.9, 0.8, 0.6, 0.4, 0.2)
GAINS = tuple(round(1.0 - lam, 6) for lam in LAMBDAS)
#: the rate the comparison at a matched rate uses: λ = 0.9, gain 0.1 per tick
MATCHED = 0.9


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
    from socovs_ros.core.scenario import load_scenario
    from socovs_ros.tools.sim_cli import simulate
    key = 'lambda' if method == 'soco' else 'gain'
    scenario = load_scenario(case, [f'controller.method={method}', f'controller.{key}={rate}',
                                    f'controller.linear_velocity_limit={LIMITS[0]}',
                                    f'controller.angular_velocity_limit={LIMITS[1]}'])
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


def markdown(table: Dict[str, dict], machine: str) -> str:
    """The doc: the table and how to rerun it."""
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
    return '\n'.join(lines + [_row(name, runs) for name, runs in table.items()]) + '\n'


def _row(name: str, runs: dict) -> str:
    soco, ibvs = best(runs['soco']), best(runs['ibvs'])
    ratio = f'{soco[1].seconds / ibvs[1].seconds:.2f}' if soco and ibvs else '–'
    cells = [_cell(runs['soco'].get(MATCHED)), _cell(runs['ibvs'].get(round(1.0 - MATCHED, 6))),
             f'{_cell(soco[1])} ({soco[0]:g})' if soco else 'none converged',
             f'{_cell(ibvs[1])} ({ibvs[0]:g})' if ibvs else 'none converged', ratio]
    return f'| {name} | ' + ' | '.join(cells) + ' |'
