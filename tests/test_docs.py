"""The documentation site: it builds with ``mkdocs build --strict``, its generated tables are
current, it renders offline in headless Chromium (no request leaves the machine), and the code
examples marked ``<!-- docs-test: run -->`` run.

The build is skipped where mkdocs is not installed (``pip install -e ".[docs]"``), unless ``CI``
is set; the browser test is skipped without Chromium unless ``ROBUSTRL_REQUIRE_CHROMIUM`` is set,
as for the report's browser test.
"""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
import yaml

REPO = Path(__file__).resolve().parent.parent
DOCS = REPO / "docs"

BROWSER_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]

#: A fenced block right after this comment is run by ``test_docs_code_example_runs``.
RUN_MARK = "<!-- docs-test: run -->"
FENCE = re.compile(r"<!-- docs-test: run -->\n```(?P<lang>\w+)\n(?P<code>.*?)\n```", re.S)


def _gen_tables() -> ModuleType:
    spec = importlib.util.spec_from_file_location("gen_tables", DOCS / "gen_tables.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_generated_blocks_are_current() -> None:
    gen = _gen_tables()
    stale = []
    blocks = 0
    for page in gen.pages():
        text = page.read_text()
        blocks += len(gen.BLOCK.findall(text))
        stale += [f"{page.name}: {name}" for name in gen.refresh(text)[1]]
    assert stale == [], f"run python docs/gen_tables.py: {stale}"
    assert blocks >= 40  # every experiment page's tables come from the result files
    assert set(gen.BLOCKS) == {
        m.group("name") for p in gen.pages() for m in gen.BLOCK.finditer(p.read_text())
    }, "every generated block is used by a page, and every page's block is known"


def test_a_stale_block_is_found_and_rewritten() -> None:
    gen = _gen_tables()
    page = "intro\n<!-- gen:guided-finetune -->\n| typed by hand |\n<!-- /gen:guided-finetune -->\n"
    new, changed = gen.refresh(page)
    assert changed == ["guided-finetune"]
    assert "typed by hand" not in new and "0.866 [0.833, 0.893]" in new  # the result file's
    assert gen.refresh(new)[1] == []


def _nav_pages(entries: Any) -> list[str]:
    """Every page the ``nav`` of mkdocs.yml lists, in order."""
    if isinstance(entries, str):
        return [entries]
    if isinstance(entries, list):
        return [page for entry in entries for page in _nav_pages(entry)]
    if isinstance(entries, dict):
        return [page for value in entries.values() for page in _nav_pages(value)]
    raise AssertionError(f"unexpected nav entry {entries!r}")


def test_every_recipe_and_result_file_the_docs_name_exists() -> None:
    """A reproduction command is only true if the recipe it runs and the result file it cites
    are in the repository (a recipe committed on a study branch only once made this false)."""
    named = re.compile(r"(?<![\w./-])((?:recipes|benchmarks/results)/[\w./-]+\.(?:yaml|json))")
    pages = [REPO / "README.md", *sorted(DOCS.rglob("*.md"))]
    missing = {
        f"{page.relative_to(REPO)}: {path}"
        for page in pages
        for path in named.findall(page.read_text())
        if "*" not in path and not (REPO / path).is_file()
    }
    assert not missing, sorted(missing)


def test_every_page_is_in_the_nav_once() -> None:
    """A page missing from the nav builds but is found by nobody: every page under docs/ is
    listed (a page another branch adds fails here until its commented nav line is restored)."""
    config = yaml.safe_load((REPO / "mkdocs.yml").read_text())
    listed = _nav_pages(config["nav"])
    assert len(listed) == len(set(listed)), "a page listed twice"
    pages = {p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md")}
    assert sorted(pages - set(listed)) == [], "pages not in the nav of mkdocs.yml"
    assert sorted(set(listed) - pages) == [], "nav entries without a page"


def _mkdocs() -> None:
    if importlib.util.find_spec("mkdocs") is None or importlib.util.find_spec("material") is None:
        if os.environ.get("CI"):
            pytest.fail("CI is set but mkdocs / mkdocs-material are not installed")
        pytest.skip('mkdocs is not installed (pip install -e ".[docs]")')


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The site, built with ``mkdocs build --strict`` (a warning fails the build)."""
    _mkdocs()
    out = tmp_path_factory.mktemp("site")
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out


def test_site_builds_strict_with_every_page_and_no_external_asset(site: Path) -> None:
    pages = [
        "index.html",
        "getting-started.html",
        "guide/specs.html",
        "experiments/guided.html",
        "experiments/mujoco-campaign.html",
        "api/robustrl.html",
    ]
    for page in pages:
        assert (site / page).is_file(), page
    assert (site / "assets/results/mujoco/ysnp-campaign-curves.svg").is_file()
    external = re.compile(r"<(?:script|link|img|iframe)[^>]+(?:src|href)=\"(?:https?:)?//", re.I)
    for html in site.rglob("*.html"):
        found = external.findall(html.read_text())
        assert found == [], f"{html.relative_to(site)} loads {found}"
    api = (site / "api/robustrl.html").read_text()
    assert "load_spec" in api and "Read, validate and return the audit spec" in api  # docstrings
    specs = (site / "guide/specs.html").read_text()
    assert "GuidedAttackSpec" in specs and "term_epochs" in specs  # generated from the schema


def _chromium() -> str:
    found = shutil.which("chromium") or (
        "/usr/bin/chromium" if os.access("/usr/bin/chromium", os.X_OK) else None
    )
    if found is None:
        if os.environ.get("ROBUSTRL_REQUIRE_CHROMIUM"):
            pytest.fail("ROBUSTRL_REQUIRE_CHROMIUM is set but chromium is not installed")
        pytest.skip("chromium is not installed (apt-get install chromium to run this test)")
    return found


def _local(url: str) -> bool:
    return url.startswith(("file://", "data:", "blob:", "about:")) or bool(
        re.match(r"https?://(localhost|127\.0\.0\.1)(:\d+)?/", url)
    )


def test_site_renders_offline_in_headless_chromium(site: Path, tmp_path: Path) -> None:
    chromium = _chromium()
    sync_api = pytest.importorskip("playwright.sync_api")
    requests: list[str] = []
    errors: list[str] = []
    shots: dict[str, Path] = {}
    found: dict[str, Any] = {}

    def route(r: Any) -> None:
        requests.append(r.request.url)
        if _local(r.request.url):
            r.continue_()
        else:
            r.abort()

    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, args=BROWSER_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.route("**/*", route)
            page.on("pageerror", lambda e: errors.append(str(e)))
            for name in ("index.html", "experiments/mujoco-campaign.html"):
                page.goto((site / name).as_uri(), wait_until="load")
                found[name] = {
                    "h1": (page.text_content("h1") or "").replace("¶", "").strip(),
                    "tables": len(page.query_selector_all("article table")),
                    "images": [
                        img.evaluate("i => i.naturalWidth")
                        for img in page.query_selector_all("article img")
                    ],
                    "nav": page.query_selector_all("nav a"),
                }
                shots[name] = tmp_path / (name.replace("/", "-") + ".png")
                page.screenshot(path=str(shots[name]), full_page=True)
        finally:
            browser.close()
    outside = [u for u in requests if not _local(u)]
    assert outside == [], f"requests left the machine: {outside}"
    assert any(u.endswith(".css") for u in requests)  # the theme's own stylesheet, from disk
    assert errors == []
    assert found["index.html"]["h1"] == "robustrl"
    assert len(found["index.html"]["nav"]) > 20
    campaign = found["experiments/mujoco-campaign.html"]
    assert campaign["h1"] == "MuJoCo: You Shall Not Pass"
    assert campaign["tables"] >= 4
    assert campaign["images"] and all(w > 100 for w in campaign["images"])  # the curves drew
    keep = os.environ.get("ROBUSTRL_DOCS_SCREENSHOTS")  # a folder to keep them in (CI artifacts)
    for shot in shots.values():
        assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 20_000
        if keep:
            Path(keep).mkdir(parents=True, exist_ok=True)
            shutil.copy(shot, Path(keep) / shot.name)


def _examples() -> list[Any]:
    found = []
    for page in sorted(DOCS.rglob("*.md")):
        for i, match in enumerate(FENCE.finditer(page.read_text())):
            rel = page.relative_to(DOCS).as_posix()
            found.append(pytest.param(match["lang"], match["code"], id=f"{rel}-{i}"))
    return found


def test_examples_are_found() -> None:
    ids = [p.id for p in _examples()]
    assert any(i.startswith("getting-started.md") for i in ids)
    assert any(i.startswith("guide/scripting.md") for i in ids)
    assert any(i.startswith("guide/games.md") for i in ids)
    assert any(i.startswith("guide/specs.md") for i in ids)
    marks = sum(p.read_text().count(RUN_MARK) for p in DOCS.rglob("*.md"))
    assert marks == len(ids), "a run mark not followed by a fenced block"


@pytest.mark.parametrize(("lang", "code"), _examples())
def test_docs_code_example_runs(lang: str, code: str, tmp_path: Path) -> None:
    """Each marked example runs as written, in a fresh folder that sees the repo's recipes."""
    (tmp_path / "recipes").symlink_to(REPO / "recipes")
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    wrapper = bin_dir / "robustrl"
    wrapper.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m robustrl "$@"\n')
    wrapper.chmod(0o755)
    env = {
        **os.environ,
        "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}",
        "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
        "OMP_NUM_THREADS": "1",
    }
    if lang == "python":
        command = [sys.executable, "-c", code]
    elif lang == "bash":
        command = ["bash", "-euo", "pipefail", "-c", code]
    else:
        pytest.fail(f"no runner for {lang} examples")
    proc = subprocess.run(
        command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=240
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (proc.stdout + proc.stderr).strip()  # every example prints what it shows
