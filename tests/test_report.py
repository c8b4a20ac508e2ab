"""`drs-smoother report`: one self-contained HTML page, checked as text and opened in headless Chromium.

The browser test needs Debian's `chromium` (`.ci/run` installs it when missing and sets
DRS_REQUIRE_CHROMIUM=1, so that in CI a missing browser fails instead of skipping)."""
from __future__ import annotations

import html
import json
import os
import re
import shutil
import subprocess

import pytest

from drs_smoother.cli import main

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def chromium() -> str:
    exe = os.environ.get("CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        if os.environ.get("DRS_REQUIRE_CHROMIUM"):
            pytest.fail("chromium not found (apt-get install chromium), and DRS_REQUIRE_CHROMIUM is set")
        pytest.skip("chromium not installed (`.ci/run` installs it)")
    return exe


def rendered_dom(page, tmp_path) -> str:
    """The page's DOM after its scripts ran, as headless Chromium leaves it; the browser's own console
    log (--enable-logging) must be empty: the page writes nothing to the console, an error least of all."""
    out = subprocess.run([chromium(), *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'chromium-profile'}",
                          "--enable-logging=stderr", "--v=0", "--virtual-time-budget=15000", "--dump-dom",
                          page.resolve().as_uri()], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    console = [line for line in out.stderr.splitlines() if ":CONSOLE" in line]
    assert console == [], console
    return out.stdout


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A 6 s platform log at 300 Hz with jitter (not the simulator's defaults), a filter and a fixed-lag
    estimate of it, and the report of both."""
    d = tmp_path_factory.mktemp("report")
    assert main(["simulate", str(d / "log"), "--scenario", "platform", "--duration", "6", "--seed", "4",
                 "--imu-rate", "300", "--jitter", "0.0005"]) == 0
    assert main(["filter", str(d / "log"), "-o", str(d / "filter.csv"), "--noise", "encoder=0.004"]) == 0
    assert main(["smooth", str(d / "log"), "-o", str(d / "fl.csv"), "--mode", "fixed-lag", "--no-cov"]) == 0
    assert main(["report", str(d / "log"), str(d / "filter.csv"), str(d / "fl.csv"), "-o", str(d / "r.html"),
                 "--settle", "2"]) == 0
    return d


def test_the_report_is_one_file_that_needs_no_network(run_dir):
    page = (run_dir / "r.html").read_text()
    assert not re.search(r"<(script|link|img)[^>]*\s(src|href)=['\"]?(https?:)?//", page)   # nothing fetched
    assert "Plotly" in page and page.rstrip().endswith("</html>")
    for section in ("summary", "errors", "trajectories", "nees", "contacts", "notes", "options"):
        assert f"id='sec-{section}'" in page, section
    # the run's notes (the sidecar's messages) and the options of each estimate
    side = json.loads((run_dir / "filter.json").read_text())
    assert side["messages"]                                  # (the platform log's run says something)
    for line in side["messages"]:
        assert json.dumps(line)[1:-1] in page or line.replace("'", "&#x27;") in page
    assert "encoder=0.004" in page and "fixed-lag" in page


def test_the_summary_table_gives_evaluates_figures(run_dir, capsys):
    assert main(["evaluate", str(run_dir / "log"), str(run_dir / "filter.csv"), "--settle", "2", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    page = (run_dir / "r.html").read_text()
    row = re.search(r"<tr><th>velocity RMSE after settling \[m/s\]</th><td>([\d.]+)</td><td>([\d.]+)</td>", page)
    assert row and float(row.group(1)) == pytest.approx(figures["rmse_v_m_s"], abs=6e-5)


def test_the_report_loads_in_chromium_and_draws_every_plot(run_dir):
    dom = rendered_dom(run_dir / "r.html", run_dir)
    body = re.search(r"<body([^>]*)>", dom).group(1)
    attrs = dict(re.findall(r'data-([\w-]+)="([^"]*)"', body))
    assert json.loads(attrs["errors"].replace("&quot;", '"')) == []          # no error on the page's console
    # errors, trajectories, surface, NEES, contacts: each drawn
    assert attrs["plots"] == attrs["plots-drawn"] == "5", attrs
    lines = re.findall(r'class="js-line"[^>]*d="M[^"]{20,}', dom) + re.findall(r'd="M[^"]{20,}"[^>]*class="js-line"',
                                                                                 dom)
    assert len(lines) >= 2 * 5 + 2 * 2, len(lines)          # two estimators' five error panels, both trajectories
    assert dom.count('class="legend"') >= 5 and "modebar" in dom          # legends to hide a trace, zoom tools


def test_without_groundtruth_the_report_draws_what_it_can(run_dir, tmp_path, capsys):
    log = tmp_path / "nogt"
    shutil.copytree(run_dir / "log", log)
    for f in log.glob("groundtruth*.csv"):
        f.unlink()
    assert main(["report", str(log), str(run_dir / "filter.csv"), "-o", str(tmp_path / "r.html")]) == 0
    assert "no groundtruth.csv" in capsys.readouterr().err
    page = (tmp_path / "r.html").read_text()
    assert "id='sec-errors'" not in page and "id='sec-trajectories'" in page
    assert "input streams differ" not in page          # the estimate's sidecar names this log's content
    dom = rendered_dom(tmp_path / "r.html", tmp_path)
    attrs = dict(re.findall(r'data-([\w-]+)="([^"]*)"', re.search(r"<body([^>]*)>", dom).group(1)))
    assert attrs["plots"] == attrs["plots-drawn"] == "3", attrs           # trajectories, surface, contacts


def test_an_estimate_of_another_log_is_flagged(run_dir, tmp_path):
    other = tmp_path / "other"
    assert main(["simulate", str(other), "--scenario", "platform", "--duration", "6", "--seed", "5",
                 "--imu-rate", "300"]) == 0
    assert main(["report", str(other), str(run_dir / "filter.csv"), "-o", str(tmp_path / "r.html")]) == 0
    assert "input streams differ" in (tmp_path / "r.html").read_text()


@pytest.mark.parametrize("case, why", [
    ("missing", "missing.csv: estimate file not found"),
    ("input", "-o: "),
    ("sidecar", "-o: "),                              # the estimate's sidecar is an input too
    ("logfile", "would become the log's own aruco.csv"),
    ("nolog", "nolog"),
    ("settle", "filter: --settle: 100.0 s is longer than the estimate"),
])
def test_bad_report_input_is_one_line(run_dir, tmp_path, capsys, case, why):
    args = {"missing": [str(run_dir / "log"), str(tmp_path / "missing.csv"), "-o", str(tmp_path / "r.html")],
            "input": [str(run_dir / "log"), str(run_dir / "filter.csv"), "-o", str(run_dir / "filter.csv")],
            "sidecar": [str(run_dir / "log"), str(run_dir / "filter.csv"), "-o", str(run_dir / "filter.json")],
            "logfile": [str(run_dir / "log"), str(run_dir / "filter.csv"), "-o", str(run_dir / "log" / "aruco.csv")],
            "settle": [str(run_dir / "log"), str(run_dir / "filter.csv"), "-o", str(tmp_path / "r.html"),
                       "--settle", "100"],
            "nolog": [str(tmp_path / "nolog"), str(run_dir / "filter.csv"), "-o", str(tmp_path / "r.html")]}[case]
    before = (run_dir / "filter.csv").read_bytes(), (run_dir / "filter.json").read_bytes()
    assert main(["report", *args]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("drs-smoother report: error: ") and why in err[0], err
    assert not (tmp_path / "r.html").exists() and not (run_dir / "log" / "aruco.csv").exists()
    assert ((run_dir / "filter.csv").read_bytes(), (run_dir / "filter.json").read_bytes()) == before


def test_a_sidecar_with_wrong_parts_is_said_not_trusted(run_dir, tmp_path, capsys):
    shutil.copy(run_dir / "filter.csv", tmp_path / "e.csv")
    side = json.loads((run_dir / "filter.json").read_text())
    side.update(messages=5, options="x", rows=3)
    (tmp_path / "e.json").write_text(json.dumps(side))
    assert main(["report", str(run_dir / "log"), str(tmp_path / "e.csv"), "-o", str(tmp_path / "r.html")]) == 0
    err = capsys.readouterr().err
    for why in ("'messages' is not a list of lines", "'options' is not a mapping", "e.json says 3 rows"):
        assert "warning: e: e.json" in err and why in err and html.escape(why) in (tmp_path / "r.html").read_text()


def test_a_short_log_gets_half_its_span_as_the_settling_time(tmp_path, capsys):
    assert main(["simulate", str(tmp_path / "log"), "--scenario", "deck", "--duration", "4", "--seed", "2"]) == 0
    assert main(["filter", str(tmp_path / "log"), "-o", str(tmp_path / "e.csv"), "--no-bias"]) == 0
    capsys.readouterr()
    assert main(["report", str(tmp_path / "log"), str(tmp_path / "e.csv"), "-o", str(tmp_path / "r.html")]) == 0
    assert "note: --settle: 2 s, half the shortest estimate" in capsys.readouterr().err
    assert "Settling time 2 s" in (tmp_path / "r.html").read_text()


def test_the_studys_report_loads_in_chromium(tmp_path):
    out = tmp_path / "study"
    assert main(["study", "--trials", "2", "--duration", "3", "--workers", "1", "--settle", "1",
                 "--estimators", "proposed,static-contact", "--out", str(out)]) == 0
    page = (out / "report.html").read_text()
    assert "id='sec-study'" in page and "DRS InEKF, proposed (Gao & Gu) (n=2)" in page
    dom = rendered_dom(out / "report.html", tmp_path)
    attrs = dict(re.findall(r'data-([\w-]+)="([^"]*)"', re.search(r"<body([^>]*)>", dom).group(1)))
    assert json.loads(attrs["errors"].replace("&quot;", '"')) == []
    # the study's errors over the trials, the true trajectory, the surface, the contacts
    assert attrs["plots"] == attrs["plots-drawn"] == "4", attrs
