"""socovs-sweep: a Monte Carlo study of the methods on random tasks (spec: config/sweeps/*.yaml).

    socovs-sweep config/sweeps/robustness_1000.yaml --out out/sweeps --update-doc docs/robustness.md
    socovs-sweep SPEC.yaml --tasks 50 --workers 1          # a quick look, in this process
    socovs-sweep SPEC.yaml --dask tcp://host:8786         # on a Dask cluster (pip install dask[distributed])

The tasks run on a process pool with one worker per core (or `--workers`), or on the Dask cluster at
the given scheduler address; a progress bar goes to stderr. It writes <out>/<name>.md (the table of
success rates with Wilson 95% intervals), <name>.json (every task and run) and <name>.png (the plot),
and with --update-doc replaces the generated block of that Markdown file. Exit status 0, or 2 for a
bad spec or arguments (one line on stderr).
"""
import json
import os
import platform
import sys
import textwrap
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from functools import partial
from pathlib import Path

from socovs_ros.core.errors import ConfigError
from socovs_ros.tools.cli import OneLineParser
from socovs_ros.tools.sweep import RATES, load_spec, markdown_table, run_task, statistics

BEGIN, END = '<!-- socovs-sweep: begin -->', '<!-- socovs-sweep: end -->'
#: seconds to reach a Dask scheduler before --dask is an error
DASK_CONNECT_TIMEOUT_S = 10


class Progress:
    """A progress bar on stderr: a bar with rate and ETA on a terminal, a line per 10% otherwise."""

    def __init__(self, total: int, stream=None):
        self.total, self.done, self.start = total, 0, time.monotonic()
        self.stream = sys.stderr if stream is None else stream
        self.tty, self.last = self.stream.isatty(), -1

    def step(self) -> None:
        self.done += 1
        elapsed = time.monotonic() - self.start
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else 0.0
        filled = int(30 * self.done / self.total)
        text = (f'[{"#" * filled}{"." * (30 - filled)}] {self.done}/{self.total} tasks, '
                f'{rate:.2f}/s, ETA {eta:.0f} s')
        if self.tty:
            print('\r' + text, end='\n' if self.done == self.total else '', file=self.stream, flush=True)
        elif 10 * self.done // self.total > self.last:
            self.last = 10 * self.done // self.total
            print(text, file=self.stream, flush=True)


def run_all(spec, workers: int, dask_address=None, progress=None) -> list:
    """run_task for every task, in task order: in this process, a process pool or on a Dask cluster."""
    job = partial(run_task, spec)
    indices = range(spec.tasks)
    results = []
    tick = progress.step if progress is not None else (lambda: None)
    if dask_address:
        try:
            from distributed import Client, as_completed as dask_completed
        except ImportError:
            raise ConfigError('--dask: needs the optional extra: pip install "dask[distributed]"') from None
        try:
            client = Client(dask_address, timeout=DASK_CONNECT_TIMEOUT_S)
        except (OSError, ValueError, TypeError) as exc:
            raise ConfigError(f'--dask {dask_address}: cannot connect to the scheduler ({exc})') from None
        with client:
            for future in dask_completed(client.map(job, indices, pure=False)):
                results.append(future.result())
                tick()
    elif workers == 1:
        for index in indices:
            results.append(job(index))
            tick()
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for future in as_completed([pool.submit(job, i) for i in indices]):
                results.append(future.result())
                tick()
    return sorted(results, key=lambda r: r['index'])


def plot(spec, table, path: Path) -> None:
    """Grouped bars of every rate per method with the Wilson intervals."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(9, 4))
    width = 0.8 / len(table)
    for k, (method, row) in enumerate(table.items()):
        x = [i + k * width for i in range(len(RATES))]
        p = [100 * row[r]['p'] for r in RATES]
        err = [[100 * (row[r]['p'] - row[r]['ci'][0]) for r in RATES],
               [100 * (row[r]['ci'][1] - row[r]['p']) for r in RATES]]
        ax.bar(x, p, width, yerr=err, capsize=3, label=method)
    ax.set_xticks([i + 0.4 - width / 2 for i in range(len(RATES))], [textwrap.fill(r, 16) for r in RATES])
    ax.set_ylabel('% of tasks (Wilson 95% interval)')
    ax.set_ylim(0, 105)
    ax.set_title(f'{spec.name}: {spec.tasks} random tasks')
    ax.legend(loc='lower left', fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report(spec, table, spec_path, seconds: float, where: str) -> str:
    """The generated Markdown block: the command, the machine, the table."""
    machine = f'{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, ' \
              f'{platform.platform()}'
    return (f'`socovs-sweep {spec_path}` ({spec.tasks} tasks, seed {spec.seed}; {where}, '
            f'{seconds:.0f} s on {machine}, {time.strftime("%Y-%m-%d")}):\n\n{markdown_table(spec, table)}\n')


def update_doc(path: Path, block: str) -> None:
    """Replace the text between BEGIN and END in the Markdown file `path`."""
    text = path.read_text()
    if BEGIN not in text or END not in text:
        raise ConfigError(f'--update-doc {path}: no {BEGIN} ... {END} block to replace')
    head, rest = text.split(BEGIN, 1)
    path.write_text(f'{head}{BEGIN}\n{block}{END}{rest.split(END, 1)[1]}')


def main(argv=None) -> int:
    parser = OneLineParser(prog='socovs-sweep', description='Monte Carlo study of the servo methods.')
    parser.add_argument('spec', help='sweep spec YAML (see config/sweeps/)')
    parser.add_argument('--tasks', type=int, help='number of tasks instead of the spec\'s')
    parser.add_argument('--workers', type=int, default=os.cpu_count() or 1,
                        help='processes (default: one per core; 1: in this process)')
    parser.add_argument('--dask', metavar='ADDRESS', help='Dask scheduler, e.g. tcp://host:8786')
    parser.add_argument('--out', default='out/sweeps', help='output directory (default out/sweeps)')
    parser.add_argument('--update-doc', metavar='MD',
                        help='replace the generated block of this Markdown file')
    args = parser.parse_args(argv)
    if args.workers < 1:
        parser.error(f'--workers: must be >= 1, got {args.workers}')
    try:
        spec = load_spec(args.spec, args.tasks)
        start = time.monotonic()
        results = run_all(spec, args.workers, args.dask, Progress(spec.tasks))
        seconds = time.monotonic() - start
        table = statistics(spec, results)
        where = f'Dask at {args.dask}' if args.dask else f'{args.workers} process(es)'
        block = report(spec, table, args.spec, seconds, where)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / f'{spec.name}.md').write_text(block)
        data = {'table': table, 'tasks': results}
        (out / f'{spec.name}.json').write_text(json.dumps(data, indent=1) + '\n')
        plot(spec, table, out / f'{spec.name}.png')
        if args.update_doc:
            update_doc(Path(args.update_doc), block)
    except ConfigError as exc:
        print(f'socovs-sweep: error: {exc}', file=sys.stderr)
        return 2
    except OSError as exc:
        print(f'socovs-sweep: error: cannot write output: {exc}', file=sys.stderr)
        return 2
    print(block)
    print(f'wrote {out / spec.name}.md, .json, .png')
    return 0


if __name__ == '__main__':
    sys.exit(main())
