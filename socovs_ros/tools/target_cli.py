"""socovs-target: a dot target or a fiducial marker as a page to print at true scale.

    socovs-target print TARGET.yaml|CASE.yaml [--out DIR]

writes DIR/<name>.pdf and DIR/<name>.svg (vision.print_target): the dots, their indices, the target
frame's axes (a marker: its cells, quiet zone, corner indices, family and id), a 50 mm scale bar and
how to check the print with a ruler. Print at 100 % ("actual
size", no "fit to page"), then measure the scale bar. Exit status 0, or 2 for a bad file or argument
(one line on stderr).
"""
import sys
from pathlib import Path

from socovs_ros.core.errors import ConfigError
from socovs_ros.tools.cli import OneLineParser
from socovs_ros.vision.print_target import layout, page_pdf, page_svg
from socovs_ros.vision.target import load_target_or_case


def main(argv=None) -> int:
    parser = OneLineParser(prog='socovs-target',
                           description='Dot and marker targets: a page to print at true scale.')
    commands = parser.add_subparsers(dest='command', required=True, parser_class=OneLineParser)
    printing = commands.add_parser('print', help='write the target as PDF and SVG at true scale')
    printing.add_argument('target', help='a target file (config/targets) or a case file (config/cases)')
    printing.add_argument('--out', default='.', help='directory for <name>.pdf and <name>.svg')
    args = parser.parse_args(argv)
    try:
        page = layout(load_target_or_case(args.target))
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        stem = Path(args.target).stem
        (out / f'{stem}.pdf').write_bytes(page_pdf(page))
        (out / f'{stem}.svg').write_text(page_svg(page), encoding='utf-8')
    except (ConfigError, OSError) as error:
        print(f'socovs-target: error: {error}', file=sys.stderr)
        return 2
    print(f'wrote {out / stem}.pdf and .svg: {page.width:.1f} x {page.height:.1f} mm; print at 100 % and '
          'check the 50 mm scale bar with a ruler')
    return 0


if __name__ == '__main__':
    sys.exit(main())
