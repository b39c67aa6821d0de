"""The grid of issue #15 part 2: every case x λ x velocity limits with SOCO, the continuous margin.

    PYTHONPATH=. python test/visibility_grid.py [OUT.json]    # prints docs/visibility.md's table

min_bounds_margin_px is the simulator's (core.simulator): the smallest signed distance of the TRUE image
points to the bounds over the whole executed motion, 10 samples inside every tick.
"""
import json
import sys
from pathlib import Path

from socovs_ros.core.scenario import load_scenario
from socovs_ros.tools.sim_cli import simulate

CASES = sorted(Path(__file__).resolve().parent.parent.glob('config/cases/*.yaml'))
LAMBDAS = (0.99, 0.95, 0.9, 0.8, 0.6, 0.4)
#: the velocity boxes (3.23) of the grid: none, the node's default limits, and ten times as fast
LIMIT_VALUES = {'none': (), '0.05 m/s, 0.5 rad/s': (0.05, 0.5), '0.5 m/s, 1 rad/s': (0.5, 1.0)}
LIMITS = {name: [f'controller.{key}={value}' for key, value in
                 zip(('linear_velocity_limit', 'angular_velocity_limit'), values)]
          for name, values in LIMIT_VALUES.items()}
#: a run's margin below this counts as outside (issue #15: 0 runs below -0.01 px)
TOLERANCE_PX = -0.01


def run(case: Path, lam: float, limits: str) -> dict:
    """One grid run's metrics (name, λ, limits, status, steps, min_bounds_margin_px)."""
    scenario = load_scenario(case, [f'controller.lambda={lam}', 'controller.method=soco'] + LIMITS[limits])
    m = simulate(scenario).metrics
    return {'case': case.stem, 'lambda': lam, 'limits': limits, 'status': str(m['status']),
            'steps': m['steps'], 'bounded': scenario.image_bounds is not None,
            'margin': m['min_bounds_margin_px']}


def table(rows) -> str:
    """Markdown: per case and limit set, the smallest margin over λ and the runs that did not converge."""
    lines = ['| case | limits | min margin over λ (px) | runs < -0.01 px | not converged (λ: status) |',
             '|---|---|---|---|---|']
    for case in sorted({r['case'] for r in rows}):
        for limits in LIMITS:
            group = [r for r in rows if r['case'] == case and r['limits'] == limits]
            if not group:
                continue
            bad = sum(r['margin'] < TOLERANCE_PX for r in group)
            stuck = ', '.join(f"{r['lambda']}: {r['status']}" for r in group if r['status'] != 'converged')
            kind = '' if group[0]['bounded'] else ' (image border)'
            lines.append(f"| {case}{kind} | {limits} | {min(r['margin'] for r in group):.3f} | {bad} | "
                         f"{stuck or '-'} |")
    return '\n'.join(lines)


def main(argv) -> int:
    out = Path(argv[0]) if argv else None
    rows = []
    for case in CASES:
        for limits in LIMITS:
            for lam in LAMBDAS:
                rows.append(run(case, lam, limits))
                print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
                if out:
                    out.write_text(json.dumps(rows, indent=1) + '\n')
    print(table(rows))
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
