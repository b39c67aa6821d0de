"""socovs-target print: the PDF and the SVG measure what the target file declares (read back here by
parsing the files themselves: the SVG's circles, the PDF's MediaBox, xref and circle paths)."""
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from itertools import combinations
from pathlib import Path

import numpy as np
import pytest

from socovs_ros.vision.print_target import KAPPA, MM_TO_PT, SCALE_BAR_MM
from socovs_ros.vision.target import load_target_or_case

ROOT = Path(__file__).resolve().parents[1]
TARGETS = [ROOT / 'config' / 'targets' / 'crs_a255_dots.yaml',
           ROOT / 'config' / 'cases' / 'a255_exp3_rot60.yaml',
           ROOT / 'config' / 'cases' / 'case1_general.yaml']
SVG = '{http://www.w3.org/2000/svg}'


def run(*args):
    return subprocess.run([sys.executable, '-m', 'socovs_ros.tools.target_cli', *map(str, args)],
                          capture_output=True, text=True, timeout=60)


def svg_dots(path: Path):
    """(width mm, height mm, centres (n, 2) mm with y up, radii mm) of the SVG."""
    root = ET.parse(path).getroot()
    width, height = (float(root.get(k).removesuffix('mm')) for k in ('width', 'height'))
    assert [float(v) for v in root.get('viewBox').split()] == [0.0, 0.0, width, height]   # 1 unit = 1 mm
    circles = root.findall(f'{SVG}circle')
    centres = np.array([[float(c.get('cx')), height - float(c.get('cy'))] for c in circles])
    return width, height, centres, np.array([float(c.get('r')) for c in circles])


def pdf_dots(data: bytes):
    """(width mm, height mm, centres (n, 2) mm, radii mm, line lengths mm) from the PDF's text."""
    text = data.decode('latin-1')
    # every xref offset points at its object
    xref = int(re.search(r'startxref\n(\d+)', text).group(1))
    assert text[xref:].startswith('xref')
    offsets = [int(o) for o in re.findall(r'(\d{10}) 00000 n', text)]
    assert all(text[o:].startswith(f'{k + 1} 0 obj') for k, o in enumerate(offsets))
    box = [float(v) for v in re.search(r'/MediaBox \[([^\]]+)\]', text).group(1).split()]
    centres, radii = [], []
    for m in re.finditer(r'([-\d.]+) ([-\d.]+) m ((?:[-\d.]+ ){6}c ){4}f', text):
        numbers = [float(v) for v in re.findall(r'[-\d.]+', m.group(0))]
        ends = np.array([numbers[0:2]] + [numbers[2 + 6 * k + 4:2 + 6 * k + 6] for k in range(4)])
        centre = (ends[0] + ends[2]) / 2          # the right-most and left-most points
        radius = np.linalg.norm(ends[1] - centre)  # the top point
        # a circle's Bezier: the first control point is kappa * r above the start
        assert numbers[3] - numbers[1] == pytest.approx(KAPPA * radius, abs=1e-3)
        centres.append(centre / MM_TO_PT)
        radii.append(radius / MM_TO_PT)
    lines = [np.hypot(float(x1) - float(x0), float(y1) - float(y0)) / MM_TO_PT for x0, y0, x1, y1 in
             re.findall(r'([-\d.]+) ([-\d.]+) m ([-\d.]+) ([-\d.]+) l S', text)]
    return box[2] / MM_TO_PT, box[3] / MM_TO_PT, np.array(centres), np.array(radii), lines


@pytest.mark.parametrize('path', TARGETS, ids=lambda p: p.stem)
def test_the_pdf_and_the_svg_measure_the_declared_target(tmp_path, path):
    done = run('print', path, '--out', tmp_path)
    assert done.returncode == 0, done.stderr
    target = load_target_or_case(path)
    points_mm, radii_mm = 1e3 * target.points[:, :2], 1e3 * target.dot_diameters / 2
    svg = svg_dots(tmp_path / f'{path.stem}.svg')
    pdf = pdf_dots((tmp_path / f'{path.stem}.pdf').read_bytes())
    assert pdf[:2] == pytest.approx(svg[:2], abs=1e-3)                 # the same page size, in mm
    for _, _, centres, radii, *_ in (svg, pdf):
        assert len(centres) == len(points_mm)
        np.testing.assert_allclose(radii, radii_mm, atol=1e-3)
        # at true scale and not mirrored: a translation of the target's own x, y (mm)
        np.testing.assert_allclose(centres - centres.mean(axis=0), points_mm - points_mm.mean(axis=0),
                                   atol=1e-3)
        for i, j in combinations(range(len(points_mm)), 2):
            assert np.linalg.norm(centres[i] - centres[j]) == pytest.approx(
                np.linalg.norm(points_mm[i] - points_mm[j]), abs=1e-3)
    assert any(abs(length - SCALE_BAR_MM) < 1e-3 for length in pdf[4])   # the scale bar
    page = (tmp_path / f'{path.stem}.svg').read_text()
    assert 'Check with a ruler' in page and f'the bar is {SCALE_BAR_MM:.1f} mm' in page
    assert all(f'>{i}</text>' in page for i in range(len(points_mm)))    # the dot indices


def test_a_target_that_is_not_flat_cannot_be_printed(tmp_path):
    done = run('print', ROOT / 'config' / 'cases' / 'case6_noncoplanar.yaml', '--out', tmp_path)
    assert done.returncode == 2 and 'must lie in a plane' in done.stderr
    assert len(done.stderr.splitlines()) == 1 and not list(tmp_path.iterdir())


MARKER = ROOT / 'config' / 'targets' / 'apriltag_36h11_8.yaml'


def _svg_rects(path: Path):
    """(height mm, rects (x, y, w, h) mm with y up) of the SVG's filled black rectangles."""
    root = ET.parse(path).getroot()
    height = float(root.get('height').removesuffix('mm'))
    rects = [[float(r.get(k)) for k in ('x', 'y', 'width', 'height')] for r in root.findall(f'{SVG}rect')
             if r.get('fill') == 'rgb(0,0,0)']
    return height, np.array([[x, height - y - h, w, h] for x, y, w, h in rects])


def _pdf_rects(data: bytes):
    found = re.findall(r'0\.000 g ([-\d.]+) ([-\d.]+) ([-\d.]+) ([-\d.]+) re f', data.decode('latin-1'))
    return np.array([[float(v) / MM_TO_PT for v in m] for m in found])


def test_a_marker_prints_at_its_size_and_decodes_as_its_id(tmp_path):
    """The black square is `size` across in the SVG and the PDF; the SVG's cells rasterised (10 px/mm,
    pixel centres at integers) are detected by cv2.aruco as id 8 of tag36h11, its corners where the
    square is; the page says the family, id and size."""
    import cv2

    done = run('print', MARKER, '--out', tmp_path)
    assert done.returncode == 0, done.stderr
    target = load_target_or_case(MARKER)
    edge = 1e3 * target.size
    _, rects = _svg_rects(tmp_path / 'apriltag_36h11_8.svg')
    pdf = _pdf_rects((tmp_path / 'apriltag_36h11_8.pdf').read_bytes())
    for found in (rects, pdf):
        low, high = found[:, :2].min(axis=0), (found[:, :2] + found[:, 2:]).max(axis=0)
        np.testing.assert_allclose(high - low, [edge, edge], atol=1e-3)
    np.testing.assert_allclose(np.sort(rects, axis=0), np.sort(pdf, axis=0), atol=1e-3)
    scale, quiet = 10.0, 2 * edge / target.cells
    low = rects[:, :2].min(axis=0) - quiet
    side = int(round((edge + 2 * quiet) * scale))
    image = np.full((side, side), 255, np.uint8)
    for x, y, w, h in rects:      # y up on the page, rows down in the image
        c0, c1 = (np.array([x, x + w]) - low[0]) * scale
        r0, r1 = side - (np.array([y + h, y]) - low[1]) * scale
        image[int(round(r0)):int(round(r1)), int(round(c0)):int(round(c1))] = 0
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11))
    corners, ids, _ = detector.detectMarkers(image)
    assert ids is not None and ids.ravel().tolist() == [8]
    a, b = quiet * scale - 0.5, (quiet + edge) * scale - 0.5       # pixel centres at integers
    np.testing.assert_allclose(corners[0].reshape(4, 2), [[a, a], [b, a], [b, b], [a, b]], atol=1.5)
    svg = (tmp_path / 'apriltag_36h11_8.svg').read_text()
    assert 'apriltag_36h11 id 8' in svg and f'{edge:.1f} mm' in svg
