"""Shared fixtures: the real-data folder beside the project, small generated sites."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture
def shared_data() -> Path:
    """``../shared/data``; tests that need it skip when it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real data folder {SHARED_DATA} is absent")
    return SHARED_DATA


@pytest.fixture(scope="module")
def demo():
    """The demo site as a ``Site`` (once per test module)."""
    from simlogs.demo_site import demo_site_geojson
    from uvrsab_gcs.site import site_from_geojson

    return site_from_geojson(demo_site_geojson())


@pytest.fixture
def demo_site_path(tmp_path) -> Path:
    from simlogs.demo_site import write_demo_site

    return write_demo_site(tmp_path / "demo_site.geojson")


def write_geojson(path: Path, obj) -> Path:
    path.write_text(json.dumps(obj))
    return path


# -- what make test-fast leaves out: tests that render a flight or run SfM carry the flight / sfm marker ----
#
# Each test that renders a simulated flight (simlogs.synthetic.synthetic_flight) or runs the sfm stage is
# noted while it runs (a session fixture's work counts for the test that first asks for it); at the end
# the terminal summary names those without the marker, so a quick suite that is not quick says why.

_HEAVY_CALLS: dict[str, set[str]] = {}
_CURRENT_TEST: list[str] = []


def _note_heavy(kind: str, func):
    import functools

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        result = func(*args, **kwargs)  # noted once it has rendered (bad input refused at once is not a flight)
        if _CURRENT_TEST:
            _HEAVY_CALLS.setdefault(_CURRENT_TEST[-1], set()).add(kind)
        return result

    wrapper.__wrapped_heavy__ = True
    return wrapper


def pytest_configure(config):
    import simlogs.synthetic as synthetic
    from plugins.sfm import SfmStage

    if not getattr(synthetic.synthetic_flight, "__wrapped_heavy__", False):
        synthetic.synthetic_flight = _note_heavy("flight", synthetic.synthetic_flight)
    if not getattr(SfmStage.run, "__wrapped_heavy__", False):
        SfmStage.run = _note_heavy("sfm", SfmStage.run)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    _CURRENT_TEST.append(item.nodeid)
    try:
        yield
    finally:
        _CURRENT_TEST.pop()
        unmarked = {k for k in _HEAVY_CALLS.get(item.nodeid, ()) if item.get_closest_marker(k) is None}
        if unmarked:
            _HEAVY_CALLS[item.nodeid] = unmarked
        else:
            _HEAVY_CALLS.pop(item.nodeid, None)


def pytest_terminal_summary(terminalreporter):
    if _HEAVY_CALLS:
        terminalreporter.section("tests without the marker for what they ran")
        for nodeid, kinds in sorted(_HEAVY_CALLS.items()):
            terminalreporter.line(f"{nodeid}: {', '.join(sorted(kinds))} (mark it so that make test-fast leaves it out)")


# -- the quick demo, run once per test session beside the other tests ----------------------------------------
#
# ``uvrsab demo --quick`` (three flights end to end: minutes) is the longest single item of the suite.
# When a selected test asks for ``quick_demo``, the demo starts in a child process as soon as the tests are
# collected, at a lower CPU priority (nice 10) so that the tests running meanwhile keep the CPU they need
# (their timeouts stay honest) while the demo takes what they leave idle; the tests that read it run last.

QUICK_DEMO_NICE = 10
_QUICK_DEMO: dict = {}


def _wants_quick_demo(item) -> bool:
    return "quick_demo" in getattr(item, "fixturenames", ())


def pytest_collection_modifyitems(config, items):
    items.sort(key=_wants_quick_demo)  # stable: the demo's readers last, the rest in their order


def pytest_collection_finish(session):
    if not session.config.option.collectonly and any(_wants_quick_demo(it) for it in session.items):
        _start_quick_demo(session.config)


def _start_quick_demo(config) -> None:
    import os
    import subprocess
    import sys
    import tempfile

    factory = getattr(config, "_tmp_path_factory", None)
    root = factory.mktemp("quick") if factory is not None else Path(tempfile.mkdtemp(prefix="quick-demo-"))
    out = root / "demo"
    stdout, stderr = open(root / "stdout.txt", "wb"), open(root / "stderr.txt", "wb")
    code = f"import sys; from uvrsab_gcs.cli import main; sys.exit(main(['demo', '--quick', '--out', {str(out)!r}]))"
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, stdout=stdout, stderr=stderr,
                            stdin=subprocess.DEVNULL, start_new_session=True,
                            preexec_fn=lambda: os.nice(QUICK_DEMO_NICE))
    _QUICK_DEMO.update(proc=proc, root=root, out=out, files=(stdout, stderr))


def pytest_sessionfinish(session):
    proc = _QUICK_DEMO.get("proc")
    if proc is not None and proc.poll() is None:  # the session ended before the demo (-x, ctrl-c): stop it
        import os
        import signal

        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except Exception:
            os.killpg(proc.pid, signal.SIGKILL)


@pytest.fixture(scope="session")
def quick_demo(request):
    """The quick demo's run (started when the tests were collected): its exit code, folder, what it
    printed and its summary (None when it wrote none)."""
    if "proc" not in _QUICK_DEMO:  # not started at collection: now
        _start_quick_demo(request.config)
    proc, out = _QUICK_DEMO["proc"], _QUICK_DEMO["out"]
    code = proc.wait()
    for f in _QUICK_DEMO["files"]:
        f.close()
    printed = (_QUICK_DEMO["root"] / "stdout.txt").read_text()
    if code != 0:
        print((_QUICK_DEMO["root"] / "stderr.txt").read_text()[-4000:])
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None
    return code, out, printed, summary


# -- flights rendered once per test session, shared by the test files that measure on them --------------------

INBETWEEN_FRAMES = 36  # 18 s at 2 frames/s: the first pass down the demo gap and the turn at its end


@pytest.fixture(scope="session")
def rendered_inbetween_sfm(tmp_path_factory):
    """A rendered in-between flight over the demo pair (640x360, trees in the gap) with its SRT,
    ingested at 2 frames/s, with the vegetation and sfm stages run (one thread: COLMAP's
    multi-threaded matching and mapping are not deterministic, and a test must give the same answer
    on every run; seeded, single-threaded it does). Shared by tests/test_sfm.py (the cameras and the
    cloud against the renderer's truth) and tests/test_distance.py (the gap through the whole chain).
    Returns (dataset, the stages' results, the true camera poses, truth.json)."""
    from simlogs.synthetic import FlightSettings, synthetic_flight
    from uvrsab_gcs.dataset import FlightDataset
    from uvrsab_gcs.ingest import capture_from_options, ingest_video
    from uvrsab_gcs.stages import run_stages

    base = tmp_path_factory.mktemp("inbetween_rendered")
    sim = base / "flight"
    synthetic_flight(None, "in-between", ["A", "B"], sim,
                     FlightSettings(fps=2.0, width_px=640, height_px=360, max_frames=INBETWEEN_FRAMES))
    ds_root = base / "dataset"
    ingest_video(sim / "video.mp4", sim / "flight.tlog", ds_root, capture_from_options(mission=sim / "mission.json"),
                 fps_hz=2.0, subtitle=sim / "flight.SRT")
    ds = FlightDataset(ds_root)
    results = run_stages(ds, ["vegetation", "sfm"], {"sfm": {"num_threads": 1}})
    truth = json.loads((sim / "frames_truth" / "poses.json").read_text())
    world = json.loads((sim / "truth.json").read_text())
    return ds, results, truth, world
