"""Time to goal of the shipped settings against IBVS at its best gain under the same limits (issue #15).

One run (`python -m bench.run_all bench.bench_time_to_goal`), side by side in the simulator (the node's
ServoSession, the true arm's NOMINAL drives of config/mock_demo.yaml's mock): SOCO as each shipped
parameters file sets it, on its tasks, against IBVS in the same file at each gain of
socovs_ros.tools.time_to_goal.GAINS (the fastest one that converges). config/crs_a255.yaml on the A255
tasks; config/mock_demo.yaml on `make demo`'s case. Target: SOCO / best IBVS ≤ 1 on every task.
"""
from socovs_ros.tools.time_to_goal import SHIPPED, best, shipped

#: the parameters files and their tasks: the real arm's, and the demo's (the Makefile's CASE)
FILES = ((SHIPPED[0], SHIPPED[1], False), ('mock_demo.yaml', ('a255_exp3_rot60',), True))
TARGET_RATIO = 1.0


def run():
    lines = ['## Time to goal as shipped: SOCO against IBVS at its best gain', '',
             'Simulated, the arm with its NOMINAL drives (a lagging velocity loop saturating at the joint '
             'accelerations); each file\'s rate, limits, bounds and thresholds for both methods.', '',
             '| parameters file | task | SOCO as shipped (s) | best IBVS (s, gain) | ratio | target ≤ 1 |',
             '|---|---|---|---|---|---|']
    ok = True
    for parameters_file, cases, demo in FILES:
        for case, runs in shipped(cases=cases, parameters_file=parameters_file, demo=demo).items():
            soco, ibvs = runs['soco'], best(runs['ibvs'])
            if ibvs is None:        # IBVS never converges: SOCO only has to
                met, cells = soco.converged, ['none converged', '–']
            else:
                ratio = soco.seconds / ibvs[1].seconds if soco.converged else float('inf')
                met, cells = ratio <= TARGET_RATIO, [f'{ibvs[1].seconds:.2f} ({ibvs[0]:g})', f'{ratio:.2f}']
            ok &= met
            soco_cell = f'{soco.seconds:.2f}' if soco.converged else str(soco.status)
            lines.append(f'| {parameters_file} | {case} | {soco_cell} | ' + ' | '.join(cells)
                         + f' | {"met" if met else "NOT met"} |')
    return '\n'.join(lines + ['']), ok


if __name__ == '__main__':
    print(run()[0])
