"""The report in a real browser (issue 26, item 3): a demo-like simulated flight and a user's site
with an OSM height from ``building:levels``, each rendered by headless chromium at 1280 px and
printed to an A4 PDF. Checked: nothing wider than the window at 1280 px nor than an A4 page's
printable width (a table cut at the page's edge), the banner and the estimated height on the
page the browser built, a 1280 px screenshot with ink in it, and a PDF of A4 pages whose tables
and rows are kept whole (the print rules)."""

from __future__ import annotations

import html as html_lib
import json
import re
import shutil
import subprocess
from pathlib import Path

import cv2
import pytest

from report_sites import demo_flight, user_site_flight
from uvrsab_gcs.report import write_report

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (scripts/setup.sh installs "
                                                          "Debian's chromium); the report's browser check needs it")

A4_PRINTABLE_PX = round((210 - 2 * 14) / 25.4 * 96)  # A4 less the report's 14 mm page margins, in CSS px
A4_PT = (595.28, 841.89)

# what the browser measures, written into the DOM for --dump-dom to return (ATTR: the attribute)
PROBE = """<script>(function(){var d=document.documentElement,cw=d.clientWidth,wide=[];
document.querySelectorAll('body *').forEach(function(el){var r=el.getBoundingClientRect();
if(el.id!=='a4probe'&&r.width>0&&r.right>cw+1){
wide.push(el.tagName+(el.id?'#'+el.id:'')+' right '+Math.round(r.right));}});
TARGET.setAttribute('ATTR',JSON.stringify({sw:d.scrollWidth,cw:cw,wide:wide.slice(0,8),
banner:!!document.querySelector('.banner'),text:document.body.innerText.slice(0,200000)}));})();</script>"""


def _chromium(profile: Path, *args: str, timeout: float = 90) -> subprocess.CompletedProcess:
    return subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                           "--no-first-run", "--no-pdf-header-footer", f"--user-data-dir={profile}", *args],
                          capture_output=True, text=True, timeout=timeout)


def _render(html_path: Path, profile: Path, shot: Path, pdf: Path) -> tuple[dict, dict]:
    """One chromium run: the report at 1280 px measured and screenshotted, printed to ``pdf``, and
    measured again in a hidden frame as wide as an A4 page's printable width with the report's
    print styles applied (the PDF's layout: the screen cannot emulate print media)."""
    page = html_path.read_text()
    a4 = page.replace("@media print{", "@media all{").replace(
        "</body>", PROBE.replace("TARGET", "parent.document.body").replace("ATTR", "data-a4") + "</body>")
    frame = (f"<iframe id='a4probe' style='position:absolute;left:-4000px;top:0;width:{A4_PRINTABLE_PX}px;"
             f"height:900px;border:0' srcdoc=\"{html_lib.escape(a4, quote=True)}\"></iframe>")
    probe = html_path.with_name("probe.html")
    probe.write_text(page.replace("</body>", frame + PROBE.replace("TARGET", "document.body")
                                  .replace("ATTR", "data-screen") + "</body>"))
    dom = _chromium(profile, "--window-size=1280,1800", f"--screenshot={shot}", f"--print-to-pdf={pdf}",
                    "--dump-dom", probe.as_uri()).stdout
    got = {k: re.search(rf'{k}="([^"]*)"', dom) for k in ("data-screen", "data-a4")}
    assert all(got.values()), f"chromium returned no measured page for {probe} ({dom[:200]!r})"
    screen, a4m = (json.loads(html_lib.unescape(got[k].group(1))) for k in ("data-screen", "data-a4"))
    return screen, a4m


def _pdf_pages(pdf: Path) -> tuple[int, list[tuple[float, float]]]:
    """Page count and page sizes (points) of a PDF, read from its page objects (pypdf when the
    venv has it)."""
    try:
        from pypdf import PdfReader
    except ImportError:
        raw = pdf.read_bytes()
        boxes = [tuple(float(v) for v in b.split()[2:4])
                 for b in re.findall(rb"/MediaBox\s*\[\s*([-\d.\s]+)\]", raw)]
        return len(re.findall(rb"/Type\s*/Page\b", raw)), boxes
    reader = PdfReader(str(pdf))
    return len(reader.pages), [(float(p.mediabox.width), float(p.mediabox.height)) for p in reader.pages]


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    root = tmp_path_factory.mktemp("browser")
    out = {}
    for name, make in (("demo", demo_flight), ("user", user_site_flight)):
        html_path, _, rep = write_report(make(root / name / "ds"))
        out[name] = (html_path, rep)
    return out


@pytest.mark.parametrize("which", ["demo", "user"])
@pytest.mark.slow  # 4 to 8 s in a test-fast run on the shared 2 cores (load 6)
def test_report_in_chromium_at_1280_px_and_as_an_a4_pdf(reports, which, tmp_path):
    html_path, rep = reports[which]
    html = html_path.read_text()
    profile = tmp_path / "profile"
    shot, pdf = tmp_path / "shot.png", tmp_path / "report.pdf"
    at, a4 = _render(html_path, profile, shot, pdf)
    # 1280 px: nothing sticks out of the window (a table or a code cell too wide)
    assert at["cw"] == 1280 and at["sw"] <= at["cw"], f"horizontal overflow at 1280 px: {at['wide']}"
    # an A4 page's printable width: a table wider than that is cut at the page's edge in the PDF
    assert a4["cw"] == A4_PRINTABLE_PX and a4["sw"] <= a4["cw"], \
        f"wider than an A4 page ({A4_PRINTABLE_PX} px): {a4['wide']}"
    text = at["text"]
    if which == "demo":
        assert at["banner"] and text.index("Simulated input") < text.index("Findings")
    else:
        assert not at["banner"]
        assert re.search(r"building height\s+A\s+12 m\s+map\s+estimated", text), text[:2000]
    assert "2.991 m ± 0.015 m (1 sigma)" in text and "+-" not in text
    # the screenshot a reader sees at 1280 px
    img = cv2.imread(str(shot))
    assert img is not None and img.shape[:2] == (1800, 1280)
    assert (img.min(axis=2) < 200).mean() > 0.03, "the screenshot is nearly blank"
    if which == "demo":  # the banner's red frame is in the first screen
        top = img[:400].astype(int)
        assert ((top[..., 2] > 150) & (top[..., 1] < 80) & (top[..., 0] < 80)).sum() > 500
    # printed to PDF: A4 pages, tables and their rows kept whole, the headings with what follows
    assert pdf.is_file() and pdf.read_bytes()[:5] == b"%PDF-"
    pages, sizes = _pdf_pages(pdf)
    assert 2 <= pages <= 30, pages
    assert sizes and all(abs(w - A4_PT[0]) < 2 and abs(h - A4_PT[1]) < 2 for w, h in sizes), sizes[:3]
    css = html.split("<style>", 1)[1].split("</style>", 1)[0]
    assert "@page{size:A4" in css
    for rule in ("table{", "tr,td,th{"):
        block = css.split(rule, 1)[1].split("}", 1)[0]
        assert "break-inside:avoid" in block, rule
    assert "thead{display:table-header-group}" in css
    # one table per stage in "Every parameter": each small enough for a page to hold whole
    params = html.split("<section id='parameters'>", 1)[1].split("</section>", 1)[0]
    assert params.count("<table>") == len({(r["dataset"], r["stage"]) for r in rep["parameters"]})
    assert max(t.count("<tr>") for t in params.split("<table>")[1:]) <= 40
