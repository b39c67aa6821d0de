"""socovs-compare: SOCO, IBVS and PBVS on every case -> docs/reproduction.md and docs/figures/.

    socovs-compare                  # every case and sweep (about 2 minutes): rewrites the doc and figures
    socovs-compare --search-case5   # the seeded sweep for an IBVS local minimum -> docs/case5_search.md
    socovs-compare --time-to-goal   # SOCO and IBVS under the same limits -> docs/time_to_goal.md

The claims and their criteria are in paper_claims (shared with test/test_paper_claims.py), the
Markdown in reproduction_doc, the Case 5 search in case5_search, the time to goal in time_to_goal.
"""
import os
import sys
from pathlib import Path

from socovs_ros.core.errors import ConfigError
from socovs_ros.tools.case5_search import search_case5
from socovs_ros.tools.cli import OneLineParser
from socovs_ros.tools.paper_claims import Runs, evaluate_claims
from socovs_ros.tools.reproduction_doc import document, machine, write_figures
from socovs_ros.tools.time_to_goal import markdown as time_to_goal_doc
from socovs_ros.tools.time_to_goal import shipped
from socovs_ros.tools.time_to_goal import study as time_to_goal

ROOT = Path(__file__).resolve().parents[2]


def main(argv=None) -> int:
    parser = OneLineParser(prog='socovs-compare', description='Run every case with SOCO, IBVS and PBVS '
                           'and write docs/reproduction.md with the figures.')
    parser.add_argument('--cases', type=Path, default=ROOT / 'config' / 'cases', help='case files directory')
    parser.add_argument('--out', type=Path, default=ROOT / 'docs' / 'reproduction.md', help='the doc')
    parser.add_argument('--figures', type=Path, default=ROOT / 'docs' / 'figures', help='PNG directory')
    parser.add_argument('--no-figures', action='store_true', help='do not write the PNGs')
    parser.add_argument('--search-case5', action='store_true',
                        help='instead, sweep for an IBVS local minimum: case5_search.md next to --out')
    parser.add_argument('--samples', type=int, default=200, help='poses per sweep of --search-case5')
    parser.add_argument('--time-to-goal', action='store_true',
                        help='instead, SOCO and IBVS under the same limits (and as config/crs_a255.yaml '
                        'ships them): time_to_goal.md next to --out')
    args = parser.parse_args(argv)

    def progress(line):
        print(line, file=sys.stderr)

    try:
        if args.search_case5:
            path = args.out.parent / 'case5_search.md'
            text = search_case5(args.cases, args.samples, progress)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
            print(f'wrote {path}')
            return 0
        if args.time_to_goal:
            path = args.out.parent / 'time_to_goal.md'
            table = time_to_goal(sorted(args.cases.glob('*.yaml')), progress)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(time_to_goal_doc(table, machine(), shipped(progress)))
            print(f'wrote {path}')
            return 0
        runs = Runs(args.cases, progress)
        runs.every_case()
        claims = evaluate_claims(runs)
        if not args.no_figures:
            write_figures(runs, args.figures)
        figures = os.path.relpath(args.figures, args.out.parent)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(document(runs, claims, figures))
    except (ConfigError, OSError) as exc:
        print(f'socovs-compare: error: {exc}', file=sys.stderr)
        return 2
    print(f'wrote {args.out}: {sum(c.reproduced for c in claims)} of {len(claims)} claims reproduced')
    return 0


if __name__ == '__main__':
    sys.exit(main())
