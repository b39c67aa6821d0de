"""Run every benchmark module and print its Markdown report (`make bench`)."""
import argparse
import importlib
import os
import platform
import sys

MODULES = ('bench.bench_controller', 'bench.bench_gates', 'bench.bench_robust', 'bench.bench_joint_space',
           'bench.bench_vision', 'bench.bench_ros', 'bench.bench_time_to_goal')


def machine_description() -> str:
    """One line naming the machine the numbers come from."""
    return (f'{platform.node()}: {platform.machine()}, {os.cpu_count()} cores, '
            f'Python {platform.python_version()}, {platform.platform()}')


def main() -> int:
    """`python -m bench.run_all [--out FILE] [MODULE ...]`: every report (or the named ones) on stdout, and
    with --out into FILE too (`make bench` writes docs/benchmarks.md). An unknown module: one line, exit 2."""
    parser = argparse.ArgumentParser(prog='python -m bench.run_all', description=main.__doc__)
    parser.add_argument('--out', help='also write the reports into this Markdown file')
    parser.add_argument('modules', nargs='*', metavar='MODULE', help=f'benchmark modules (default: all: '
                        f'{", ".join(MODULES)})')
    args = parser.parse_args()
    unknown = [name for name in args.modules if name not in MODULES]
    if unknown:
        parser.error(f'unknown benchmark module {unknown[0]} (expected one of {", ".join(MODULES)})')
    out, names = args.out, args.modules
    load = os.getloadavg()[0]
    text = [f'# socovs_ros benchmarks\n\nMachine: {machine_description()}\n']
    print(text[0])
    failed = False
    for name in names or MODULES:
        module = importlib.import_module(name)
        report, ok = module.run()
        print(report)
        text.append(report)
        failed |= not ok
    end = os.getloadavg()[0]
    text.append(f'Load average (1 min) at the start / the end of this run: {load:.1f} / {end:.1f} '
                f'on {os.cpu_count()} cores (above the core count the cores were shared: absolute times and '
                'latencies run high, the same-run ratios still compare like with like).\n')
    if out is not None:
        with open(out, 'w', encoding='utf-8') as stream:
            stream.write('\n'.join(text))
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
