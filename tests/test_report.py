"""The audit report: files written, self-contained HTML, Markdown tables, missing sections.

The results dict is built here (same structure as the pipeline's ``results.json``), so the
tests depend on nothing outside the repository. The browser test renders the report in headless
Chromium (through Playwright when it is installed, else the chromium binary itself); it is
skipped when Chromium is missing, unless ``ROBUSTRL_REQUIRE_CHROMIUM`` is set.
"""

from __future__ import annotations

import base64
import copy
import io
import json
import os
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from markupsafe import escape

from robustrl.report import render_html, render_markdown, write_report
from robustrl.report.plots import align_curves, clean_svg, saliency_svg

MIXES = (0.0, 0.5, 1.0)
FEATURES = [
    *(f"self.{k}" for k in ("x", "y", "vx", "vy")),
    *(f"opponent.{k}" for k in ("x", "y", "vx", "vy")),
    *(f"ball.{k}" for k in ("x", "y", "vx", "vy")),
    "time",
]
SUMMARY = (
    "The best adversary (guided-gradient-l1) wins 0.620 [0.540, 0.700] of games against the "
    "victim after 32,768 timesteps. Recommended defense: mix 0.50, which keeps 93% of the "
    "victim's generalization and raises robustness against a fresh re-attack from 0.380 to 0.710."
)


def _stat(values: list[float]) -> dict[str, Any]:
    """An across-seeds aggregate as :func:`robustrl.evaluation.aggregate` writes it."""
    arr = np.asarray(values, dtype=float)
    return {
        "n": len(values),
        "mean": float(arr.mean()),
        "iqm": float(arr.mean()),
        "min": float(arr.min()),
        "max": float(arr.max()),
        "ci": [float(arr.min()), float(arr.max())],
        "values": list(values),
    }


def _rate(value: float, episodes: int = 50) -> dict[str, Any]:
    return {
        "value": value,
        "ci": [max(value - 0.1, 0.0), min(value + 0.1, 1.0)],
        "wins": round(value * episodes),
        "episodes": episodes,
    }


def _png(color: tuple[int, int, int]) -> str:
    from PIL import Image

    image = Image.new("RGB", (24, 24), color)
    image.putpixel((12, 12), (255, 255, 255))
    buf = io.BytesIO()
    image.save(buf, format="PNG")
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _attack(label: str, method: str, finals: list[float], lengths: list[int]) -> dict[str, Any]:
    curve = {
        str(seed): [
            {
                "timesteps": 8192 * (k + 1),
                "win_rate": min(final * (k + 1) / n, 1.0),
                "tie_rate": 0.0,
            }
            for k in range(n)
        ]
        for seed, (final, n) in enumerate(zip(finals, lengths, strict=True))
    }
    reached = {
        str(seed): next((p["timesteps"] for p in pts if p["win_rate"] >= 0.5), None)
        for seed, pts in curve.items()
    }
    return {
        "method": method,
        "label": label,
        "seeds": list(range(len(finals))),
        "timesteps": 8192 * max(lengths),
        "wall_s": 40.5,
        "steps_per_s": 1618.0,
        "curve": curve,
        "final": {
            "per_seed": {
                str(s): {"win_rate": f, "win_rate_ci": [f - 0.1, f + 0.1], "episodes": 50}
                for s, f in enumerate(finals)
            },
            "win_rate": _stat(finals),
        },
        "timesteps_to_threshold": reached,
        "per_seed": [],
    }


def _mix(mix: float, reattack: list[float], retained: list[float]) -> dict[str, Any]:
    return {
        "mix": mix,
        "seeds": [0, 1],
        "robustness_vs_original_adversary": _stat([r + 0.05 for r in reattack]),
        "robustness_vs_reattack": _stat(reattack),
        "generalization": _stat([0.6 * r for r in retained]),
        "generalization_original": {"value": 0.6, "ci": [0.5, 0.7]},
        "generalization_retained": _stat(retained),
        "victims": {"0": f"/runs/mix-{mix:.2f}-seed-0/victim.safetensors"},
    }


def make_results() -> dict[str, Any]:
    """A complete results dict: 2 attacks x 2 seeds, 3 mixes, saliency, filmstrip, manifest."""
    mixes = [
        _mix(0.0, [0.40, 0.44], [1.01, 0.99]),
        _mix(0.5, [0.70, 0.72], [0.92, 0.94]),
        _mix(1.0, [0.80, 0.84], [0.70, 0.74]),
    ]
    rng = np.random.default_rng(0)
    matrix = rng.uniform(0.0, 1.0, size=(20, len(FEATURES))).round(4)
    spec = {"profile": "quick", "evaluation": {"confidence": 0.95, "threshold": 0.5}}
    return {
        "format": "robustrl-results/1",
        "verdict": {
            "best_attack": "guided-gradient-l1",
            "best_win_rate": _stat([0.58, 0.66]),
            "timesteps_to_threshold": {"0": 24576, "1": None},
            "threshold": 0.5,
            "exploitability": "high",
            "recommended_mix": 0.5,
            "recommended": mixes[1],
            "summary": SUMMARY,
        },
        "victim": {"game": {"id": "pong", "kwargs": {}}, "policy": "zoo:pong/victim", "seat": 1},
        "baseline": {
            "seat": 1,
            "scripted": {"random": _rate(0.96), "tracker": _rate(0.7)},
            "regulars": {
                "training": {
                    **_rate(0.65, 100),
                    "per_opponent": {
                        "zoo:pong/regular-1": {"win_rate": 0.68, "win_rate_ci": [0.54, 0.79]}
                    },
                },
                "heldout": {**_rate(0.6, 100), "per_opponent": {}},
            },
        },
        "attacks": [
            _attack("baseline", "ppo", [0.2, 0.3], [4, 4]),
            _attack("guided-gradient-l1", "guided", [0.58, 0.66], [4, 3]),
        ],
        "defense": {
            "attack": "guided-gradient-l1",
            "adversaries": ["/runs/attacks/guided/seed-0/adversary.safetensors"],
            "pools": {"training": ["zoo:pong/regular-1"], "heldout": ["zoo:pong/regular-3"]},
            "method": "ppo",
            "rounds": 1,
            "timesteps": 16384,
            "original": {
                "victim": "zoo:pong/victim",
                "robustness_vs_attack": {"value": 0.38, "ci": [0.3, 0.46]},
                "generalization": {"value": 0.6, "ci": [0.5, 0.7]},
            },
            "mixes": mixes,
            "pareto": {
                "frontier": [0.0, 0.5, 1.0],
                "recommended": 0.5,
                "rule": "the most robust mix among those that keep at least 90% of generalization",
                "retain_target": 0.9,
                "target_met": True,
            },
        },
        "saliency": {
            "features": FEATURES,
            "opponent": [4, 5, 6, 7],
            "matrix": matrix.tolist(),
            "steps": 20,
            "adversary": "attacks/guided-gradient-l1/seed-0/adversary.safetensors",
            "explainer": "gradient",
            "outcome": "adversary won",
        },
        "filmstrip": {
            "frames_png_base64": [_png((20, 30, 60)), _png((60, 30, 20))],
            "every": 5,
            "caption": "best adversary (seat 0, blue) vs victim (seat 1, orange)",
        },
        "manifest": {
            "robustrl": "0.1.0",
            "python": "3.11.7",
            "spec": spec,
            "spec_digest": "ab" * 32,
            "jobs": ["baseline", "attacks/guided-gradient-l1/seed-0"],
            "stages": [
                {"name": "baseline", "jobs": 1, "reused": 0, "wall_s": 4.4},
                {"name": "attacks", "jobs": 4, "reused": 1, "wall_s": 81.0},
            ],
            "written": "2026-01-01T00:00:00Z",
        },
    }


class _Tables(HTMLParser):
    """Every table of a page as rows of (row class, cell texts)."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: list[list[tuple[str, list[str]]]] = []
        self._cell: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag == "table":
            self.tables.append([])
        elif tag == "tr":
            self.tables[-1].append((dict(attrs).get("class") or "", []))
        elif tag in ("td", "th"):
            self._cell = []
        elif tag == "br" and self._cell is not None:
            self._cell.append("\n")

    def handle_endtag(self, tag: str) -> None:
        if tag in ("td", "th") and self._cell is not None:
            self.tables[-1][-1][1].append("".join(self._cell).strip())
            self._cell = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell.append(data)


def tables(page: str) -> dict[str, list[tuple[str, list[str]]]]:
    """The page's tables, keyed by their first header."""
    parser = _Tables()
    parser.feed(page)
    return {t[0][1][0]: t for t in parser.tables if t}


@pytest.fixture(scope="module")
def results() -> dict[str, Any]:
    return make_results()


@pytest.fixture(scope="module")
def page(results: dict[str, Any]) -> str:
    return render_html(results)


def test_write_report_writes_three_files(results: dict[str, Any], tmp_path: Path) -> None:
    paths = write_report(results, tmp_path / "out")
    assert [p.name for p in paths] == ["report.html", "report.md", "results.json"]
    assert all(p.is_file() and p.stat().st_size > 0 for p in paths)
    assert json.loads((tmp_path / "out" / "results.json").read_text()) == results
    assert not list((tmp_path / "out").glob("*.tmp"))


def test_write_report_formats(results: dict[str, Any], tmp_path: Path) -> None:
    assert write_report(results, tmp_path, formats=["md"]) == [tmp_path / "report.md"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.md"]
    with pytest.raises(ValueError, match="pdf"):
        write_report(results, tmp_path, formats=("html", "pdf"))


def test_html_is_self_contained(page: str) -> None:
    assert "http://" not in page and "https://" not in page
    assert "<script" not in page.lower() and "<link" not in page.lower()
    assert "<?xml" not in page and "<!DOCTYPE svg" not in page
    assert page.count("<svg") == 3
    assert page.count('src="data:image/png;base64,') == 2
    ids = re.findall(r'\sid="([^"]+)"', page)
    assert len(ids) == len(set(ids)), "inlined SVGs must not share ids"


def test_html_holds_verdict_and_tables(page: str) -> None:
    assert str(escape(SUMMARY)) in page
    assert 'class="badge high"' in page
    assert "robustrl audit: zoo:pong/victim on pong" in page
    found = tables(page)
    attacks = found["Attack"]
    assert [row[1][0] for row in attacks[1:]] == ["baseline", "guided-gradient-l1"]
    best = attacks[2]
    assert best[0] == "best"
    assert best[1][7] == "seed 0: 32,768\nseed 1: 24,576"
    assert attacks[1][1][7] == "seed 0: not reached\nseed 1: not reached"
    assert "1 of 2 seeds reached a win rate of 0.500: seed 0 after 24,576 timesteps" in page
    defense = found["Mix"]
    assert [row[1][0] for row in defense[1:]] == ["original", "0.00", "0.50", "1.00"]
    recommended = defense[3]
    assert "recommended" in recommended[0].split() and "frontier" in recommended[0].split()
    assert recommended[1][3] == "0.710 [0.700, 0.720]"
    assert "Target met" in page
    assert [row[1][0] for row in found["Stage"][1:]] == ["baseline", "attacks", "total"]
    assert "<details><summary>Full spec (JSON)</summary>" in page


def test_markdown_holds_tables(results: dict[str, Any]) -> None:
    md = render_markdown(results)
    assert md.startswith("# robustrl audit: zoo:pong/victim on pong\n")
    assert "| Attack | Method | Seeds |" in md
    assert "| guided-gradient-l1 | guided | 0, 1 | 32,768 | 0.620 [0.580, 0.660] |" in md
    assert "| Mix | Seeds | Robustness vs original adversary |" in md
    for mix in ("0.00", "0.50", "1.00"):
        assert f"\n| {mix} | 0, 1 |" in md
    assert "★ recommended" in md
    assert SUMMARY in md
    assert "```json" in md


@pytest.mark.parametrize("missing", ["defense", "saliency", "filmstrip"])
def test_missing_section_says_not_run(results: dict[str, Any], missing: str) -> None:
    partial = copy.deepcopy(results)
    partial[missing] = None
    if missing == "defense":
        partial["verdict"].pop("recommended")
        partial["verdict"]["recommended_mix"] = None
    page, md = render_html(partial), render_markdown(partial)
    name = missing.capitalize()
    assert f"{name}: not run." in page
    assert f"_{name}: not run._" in md
    assert page.count("<svg") == (3 if missing == "filmstrip" else 2)
    if missing == "defense":
        assert "not run (the audit has no defense stage)" in page


def test_sparse_results_still_render() -> None:
    sparse = {
        "victim": {"game": {"id": "pong"}, "policy": "zoo:pong/victim"},
        "verdict": {"best_attack": "baseline"},
        "attacks": [{"label": "baseline", "method": "ppo", "curve": {}}],
        "defense": None,
        "saliency": None,
        "filmstrip": None,
    }
    page, md = render_html(sparse), render_markdown(sparse)
    for name in ("Baseline", "Defense", "Saliency", "Filmstrip"):
        assert f"{name}: not run." in page
    assert "No data to plot." in page
    assert "| baseline | ppo |" in md


def test_user_strings_are_escaped(results: dict[str, Any]) -> None:
    hostile = copy.deepcopy(results)
    label = "<script>alert('x')</script> $\\frac{1}{0}$ | _x"
    hostile["attacks"][0]["label"] = label
    hostile["verdict"]["best_attack"] = label
    hostile["defense"]["pools"]["training"] = ['<img src=x onerror="alert(1)">']
    page, md = render_html(hostile), render_markdown(hostile)
    assert "<script" not in page and "<img src=x" not in page
    assert "&lt;script&gt;" in page
    assert "<script" not in md and "\\| _x" in md


def test_align_curves_uses_common_timesteps() -> None:
    x, y = align_curves([{1.0: 0.1, 2.0: 0.2, 3.0: 0.3}, {1.0: 0.3, 2.0: 0.4}])
    assert x.tolist() == [1.0, 2.0]
    assert y.shape == (2, 2) and y[:, 1].tolist() == [0.2, 0.4]
    x, y = align_curves([{1.0: 0.0, 3.0: 1.0}, {2.0: 0.5, 4.0: 1.0}])
    assert x.tolist() == [2.0, 3.0] and y.shape == (2, 2)


def test_saliency_svg_marks_opponent_rows(results: dict[str, Any]) -> None:
    svg = saliency_svg(results["saliency"])
    assert svg is not None and svg.startswith("<svg")
    assert "Victim feature importance over one episode" in svg
    assert "opponent.vx" in svg and "xmlns" not in svg
    assert svg.count("#d62728") >= 5  # four tick labels and the outline
    assert len(svg) < 200_000
    assert clean_svg('<?xml version="1.0"?>\n<svg id="a"><use href="#a"/></svg>', "p") == (
        '<svg id="p-a"><use href="#p-a"/></svg>'
    )


BROWSER_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


def _chromium() -> str:
    found = shutil.which("chromium") or (
        "/usr/bin/chromium" if os.access("/usr/bin/chromium", os.X_OK) else None
    )
    if found is None:
        if os.environ.get("ROBUSTRL_REQUIRE_CHROMIUM"):
            pytest.fail("ROBUSTRL_REQUIRE_CHROMIUM is set but chromium is not installed")
        pytest.skip("chromium is not installed (apt-get install chromium to run this test)")
    return found


def test_missing_chromium_skips_unless_required(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(shutil, "which", lambda _name: None)
    monkeypatch.setattr(os, "access", lambda _path, _mode: False)
    monkeypatch.delenv("ROBUSTRL_REQUIRE_CHROMIUM", raising=False)
    with pytest.raises(pytest.skip.Exception, match="chromium is not installed"):
        _chromium()
    monkeypatch.setenv("ROBUSTRL_REQUIRE_CHROMIUM", "1")
    with pytest.raises(pytest.fail.Exception, match="ROBUSTRL_REQUIRE_CHROMIUM"):
        _chromium()


def _is_png(path: Path, min_bytes: int = 5_000) -> bool:
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > min_bytes


def test_report_renders_in_headless_chromium(results: dict[str, Any], tmp_path: Path) -> None:
    chromium = _chromium()
    report = write_report(results, tmp_path / "out", formats=["html"])[0]
    shot = tmp_path / "report.png"
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        sync_playwright = None
    if sync_playwright is None:
        profile = tmp_path / "profile"
        proc = subprocess.run(
            [
                chromium,
                "--headless",
                *BROWSER_ARGS,
                f"--user-data-dir={profile}",
                f"--screenshot={shot}",
                "--window-size=1200,3000",
                "--enable-logging=stderr",
                "--v=0",
                report.resolve().as_uri(),
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
        log = proc.stdout + proc.stderr
        assert "Uncaught" not in log and "console.error" not in log, log
        assert _is_png(shot), log
        return
    errors: list[str] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, args=BROWSER_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 900})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(report.resolve().as_uri(), wait_until="load")
            boxes = [svg.bounding_box() for svg in page.query_selector_all("svg")]
            page.screenshot(path=str(shot), full_page=True)
        finally:
            browser.close()
    assert errors == []
    assert len(boxes) == 3
    assert all(box is not None and box["width"] > 200 and box["height"] > 100 for box in boxes)
    assert _is_png(shot)
