"""A dot target as a printable page at true scale: SVG (millimetre user units) and PDF (points).

The page holds the dots (dark on a white page, or light on a black panel for light_on_dark), each
dot's index (as in the target file, the tracker's status and debug image) in grey beside it, the target
frame's x and y axes as thin lines from its origin (z points out of the page, towards the camera: the
side the cases' goals look from), a 50 mm scale bar and the line that says how to check the print
with a ruler. Page coordinates are millimetres with y up (PDF's own; the SVG writer flips them); the
target's plane coordinates map onto them without scaling or mirroring.

A fiducial marker (vision.fiducial) is printed as its black cells (filled rectangles, the square `size`
across), a grey cut line around its white quiet zone (QUIET_ZONE_CELLS), the corner indices (target
order), its family and id, and the same scale bar.
"""
from dataclasses import dataclass, field
from typing import List, Union

import numpy as np

from socovs_ros.core.errors import ConfigError
from socovs_ros.vision.fiducial import QUIET_ZONE_CELLS, FiducialTarget
from socovs_ros.vision.target import DotTarget

MM_TO_PT = 72.0 / 25.4
SCALE_BAR_MM = 50.0
MARGIN_MM = 15.0
FOOTER_MM = 32.0          # below the dots: the scale bar and the text lines
TEXT_MM = 2.2             # text height (font size / 1.4)
MIN_WIDTH_MM = 170.0      # room for the text lines
#: Bezier control distance of a quarter circle, as a fraction of the radius
KAPPA = 4.0 * (np.sqrt(2.0) - 1.0) / 3.0


@dataclass
class Page:
    """What is drawn, in page millimetres (y up)."""

    width: float
    height: float
    panel: tuple = ()                                   # (x, y, w, h) of a black panel, light_on_dark
    circles: List[tuple] = field(default_factory=list)  # (x, y, r, grey 0..1)
    lines: List[tuple] = field(default_factory=list)    # (x0, y0, x1, y1, width, grey)
    texts: List[tuple] = field(default_factory=list)    # (x, y, size, grey, text)
    rects: List[tuple] = field(default_factory=list)    # (x, y, w, h, grey) filled


def layout(target: Union[DotTarget, FiducialTarget], margin_mm: float = MARGIN_MM) -> Page:
    """The page of a coplanar target: its dots, their indices, the frame's axes, the scale bar, the note;
    or of a marker (`marker_layout`)."""
    if isinstance(target, FiducialTarget):
        return marker_layout(target, margin_mm)
    if not target.planar or not np.allclose(target.points[:, 2], target.points[0, 2]):
        raise ConfigError('print: the target must lie in a plane z = const of its frame to be printed on '
                          'one sheet')
    xy = 1e3 * target.points[:, :2]
    radii = 1e3 * target.dot_diameters / 2.0
    low, high = (xy - radii[:, None]).min(axis=0), (xy + radii[:, None]).max(axis=0)
    label = TEXT_MM + 2.0 * radii.max()
    width = max(high[0] - low[0] + 2 * (margin_mm + label), MIN_WIDTH_MM)
    height = high[1] - low[1] + 2 * (margin_mm + label) + FOOTER_MM
    offset = np.array([(width - (high[0] - low[0])) / 2.0 - low[0], FOOTER_MM + margin_mm + label - low[1]])
    page = Page(float(width), float(height))
    ink, paper = (0.0, 1.0) if target.polarity == 'dark_on_light' else (1.0, 0.0)
    if target.polarity == 'light_on_dark':
        page.panel = (offset[0] + low[0] - label, offset[1] + low[1] - label,
                      high[0] - low[0] + 2 * label, high[1] - low[1] + 2 * label)
    centre = xy.mean(axis=0)
    for i, (p, r) in enumerate(zip(xy + offset, radii)):
        page.circles.append((float(p[0]), float(p[1]), float(r), ink))
        away = (p - offset - centre) / max(np.linalg.norm(p - offset - centre), 1e-9)
        spot = p + away * (r + radii.max() + TEXT_MM / 2.0)
        page.texts.append((float(spot[0] - TEXT_MM / 3.0), float(spot[1] - TEXT_MM / 2.0), TEXT_MM, 0.55,
                           str(i)))
    origin, reach = offset, 0.5 * min(high - low)
    axis_grey = 0.6 if paper == 1.0 else 0.45
    for (dx, dy), name in (((reach, 0.0), 'x'), ((0.0, reach), 'y')):
        page.lines.append((float(origin[0]), float(origin[1]), float(origin[0] + dx), float(origin[1] + dy),
                           0.25, axis_grey))
        page.texts.append((float(origin[0] + dx + 1.0), float(origin[1] + dy + 1.0), TEXT_MM, axis_grey,
                           name))
    spacing = np.linalg.norm(xy[1] - xy[0])
    diameters = ', '.join(f'{1e3 * d:.1f}' for d in target.dot_diameters)
    _footer(page, [f'the bar is {SCALE_BAR_MM:.1f} mm, dots 0 and 1 are {spacing:.1f} mm apart (centres).',
                   f'Dot diameters {diameters} mm; target frame x, y as drawn, z out of the page.'],
            margin_mm)
    return page


def marker_layout(target: FiducialTarget, margin_mm: float = MARGIN_MM) -> Page:
    """The page of a marker: its black cells at true size (rows of cells merged into rectangles), the cut
    line of its quiet zone, the corner indices, the family and id, the scale bar and the note."""
    edge = 1e3 * target.size
    cell = edge / target.cells
    quiet = QUIET_ZONE_CELLS * cell
    label = TEXT_MM + 2.0
    width = max(edge + 2 * (quiet + margin_mm + label), MIN_WIDTH_MM)
    height = edge + 2 * (quiet + margin_mm + label) + FOOTER_MM
    x0, top = (width - edge) / 2.0, FOOTER_MM + margin_mm + label + quiet + edge    # the square's top-left
    page = Page(float(width), float(height))
    for row, bits in enumerate(target.bits(1) == 0):
        runs = np.flatnonzero(np.diff(np.concatenate(([0], bits.astype(int), [0]))))
        for start, stop in zip(runs[::2], runs[1::2]):
            page.rects.append((float(x0 + start * cell), float(top - (row + 1) * cell),
                               float((stop - start) * cell), float(cell), 0.0))
    low, high = (x0 - quiet, top - edge - quiet), (x0 + edge + quiet, top + quiet)
    for a, b in (((low[0], low[1]), (high[0], low[1])), ((high[0], low[1]), (high[0], high[1])),
                 ((high[0], high[1]), (low[0], high[1])), ((low[0], high[1]), (low[0], low[1]))):
        page.lines.append((*map(float, a), *map(float, b), 0.2, 0.75))
    for i, (x, y, _) in enumerate(1e3 * target.points):
        spot = (x0 + edge / 2 + x * (1 + 2 * label / edge), top - edge / 2 + y * (1 + 2 * label / edge))
        page.texts.append((float(spot[0] - TEXT_MM / 3.0), float(spot[1] - TEXT_MM / 2.0), TEXT_MM, 0.55,
                           str(i)))
    _footer(page, [f'the bar is {SCALE_BAR_MM:.1f} mm, the black square {edge:.1f} mm across. Keep the '
                   'white border (cut on the grey line).',
                   f'Marker {target.family} id {target.id}; corners 0-3 are the target points; tag frame: '
                   'origin at the centre, x right, y up, z out of the page.'], margin_mm)
    return page


def _footer(page: Page, lines: List[str], margin_mm: float) -> None:
    """The scale bar with 10 mm ticks, the line that says how to print, and the target's lines of text."""
    x0, y0 = margin_mm, margin_mm + 16.0
    page.lines.append((x0, y0, x0 + SCALE_BAR_MM, y0, 0.5, 0.0))
    for k in range(int(SCALE_BAR_MM / 10.0) + 1):
        page.lines.append((x0 + 10.0 * k, y0, x0 + 10.0 * k, y0 + (3.0 if k % 5 else 5.0), 0.3, 0.0))
    page.texts.append((x0 + SCALE_BAR_MM + 3.0, y0, TEXT_MM, 0.0, f'{SCALE_BAR_MM:.0f} mm'))
    lines = ['Print at 100 % (actual size, no fit to page). Check with a ruler:', *lines]
    page.texts += [(x0, y0 - 6.0 - 4.0 * k, TEXT_MM, 0.0, text) for k, text in enumerate(lines)]


def _svg_grey(grey: float) -> str:
    level = int(round(255 * grey))
    return f'rgb({level},{level},{level})'


def page_svg(page: Page) -> str:
    """The page as SVG: width and height in mm, one user unit = 1 mm, y flipped to SVG's down."""
    H = page.height
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{page.width:.3f}mm" height="{H:.3f}mm" '
           f'viewBox="0 0 {page.width:.3f} {H:.3f}">',
           f'<rect x="0" y="0" width="{page.width:.3f}" height="{H:.3f}" fill="white"/>']
    if page.panel:
        x, y, w, h = page.panel
        out.append(f'<rect x="{x:.4f}" y="{H - y - h:.4f}" width="{w:.4f}" height="{h:.4f}" fill="black"/>')
    for x, y, w, h, grey in page.rects:
        out.append(f'<rect x="{x:.4f}" y="{H - y - h:.4f}" width="{w:.4f}" height="{h:.4f}" '
                   f'fill="{_svg_grey(grey)}"/>')
    for x, y, r, grey in page.circles:
        out.append(f'<circle cx="{x:.4f}" cy="{H - y:.4f}" r="{r:.4f}" fill="{_svg_grey(grey)}"/>')
    for x0, y0, x1, y1, w, grey in page.lines:
        out.append(f'<line x1="{x0:.4f}" y1="{H - y0:.4f}" x2="{x1:.4f}" y2="{H - y1:.4f}" '
                   f'stroke="{_svg_grey(grey)}" stroke-width="{w}"/>')
    for x, y, size, grey, text in page.texts:
        escaped = text.replace('&', '&amp;').replace('<', '&lt;')
        out.append(f'<text x="{x:.4f}" y="{H - y:.4f}" font-family="Helvetica, Arial, sans-serif" '
                   f'font-size="{size * 1.4:.3f}" fill="{_svg_grey(grey)}">{escaped}</text>')
    return '\n'.join(out + ['</svg>', ''])


def _pdf_circle(x: float, y: float, r: float) -> str:
    """A filled circle as four Bezier quarter arcs (points)."""
    k = KAPPA * r
    return (f'{x + r:.4f} {y:.4f} m {x + r:.4f} {y + k:.4f} {x + k:.4f} {y + r:.4f} {x:.4f} {y + r:.4f} c '
            f'{x - k:.4f} {y + r:.4f} {x - r:.4f} {y + k:.4f} {x - r:.4f} {y:.4f} c '
            f'{x - r:.4f} {y - k:.4f} {x - k:.4f} {y - r:.4f} {x:.4f} {y - r:.4f} c '
            f'{x + k:.4f} {y - r:.4f} {x + r:.4f} {y - k:.4f} {x + r:.4f} {y:.4f} c f')


def _pdf_content(page: Page) -> str:
    s = MM_TO_PT
    ops = []
    if page.panel:
        x, y, w, h = (v * s for v in page.panel)
        ops.append(f'0 g {x:.4f} {y:.4f} {w:.4f} {h:.4f} re f')
    for x, y, w, h, grey in page.rects:
        ops.append(f'{grey:.3f} g {x * s:.4f} {y * s:.4f} {w * s:.4f} {h * s:.4f} re f')
    for x, y, r, grey in page.circles:
        ops.append(f'{grey:.3f} g ' + _pdf_circle(x * s, y * s, r * s))
    for x0, y0, x1, y1, w, grey in page.lines:
        ops.append(f'{grey:.3f} G {w * s:.4f} w {x0 * s:.4f} {y0 * s:.4f} m {x1 * s:.4f} {y1 * s:.4f} l S')
    for x, y, size, grey, text in page.texts:
        escaped = text.replace('\\', '\\\\').replace('(', '\\(').replace(')', '\\)')
        ops.append(f'BT /F1 {size * 1.4 * s:.3f} Tf {grey:.3f} g {x * s:.4f} {y * s:.4f} Td ({escaped}) Tj '
                   'ET')
    return '\n'.join(ops)


def page_pdf(page: Page) -> bytes:
    """The page as a one-page PDF 1.4 (uncompressed, Helvetica), MediaBox the page in points."""
    content = _pdf_content(page).encode('latin-1')
    objects = [b'<< /Type /Catalog /Pages 2 0 R >>', b'<< /Type /Pages /Kids [3 0 R] /Count 1 >>',
               (f'<< /Type /Page /Parent 2 0 R /MediaBox [0 0 {page.width * MM_TO_PT:.4f} '
                f'{page.height * MM_TO_PT:.4f}] /Contents 4 0 R /Resources << /Font << /F1 5 0 R >> >> >>')
               .encode(),
               b'<< /Length %d >>\nstream\n' % len(content) + content + b'\nendstream',
               b'<< /Type /Font /Subtype /Type1 /BaseFont /Helvetica >>']
    out, offsets = bytearray(b'%PDF-1.4\n'), []
    for number, body in enumerate(objects, start=1):
        offsets.append(len(out))
        out += b'%d 0 obj\n' % number + body + b'\nendobj\n'
    xref = len(out)
    out += b'xref\n0 %d\n0000000000 65535 f \n' % (len(objects) + 1)
    out += b''.join(b'%010d 00000 n \n' % o for o in offsets)
    out += b'trailer\n<< /Size %d /Root 1 0 R >>\nstartxref\n%d\n%%%%EOF\n' % (len(objects) + 1, xref)
    return bytes(out)
