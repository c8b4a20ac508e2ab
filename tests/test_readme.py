"""The README's promises: its streaming example runs, its links resolve, it stays short."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_the_streaming_example_runs(capsys):
    block = README.split("## Streaming, from Python", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    assert 6 <= len([line for line in block.splitlines() if line.strip()]) <= 12      # short: one import line
    assert block.strip() in (ROOT / "examples" / "stream_filter.py").read_text()       # and examples/ has it
    exec(compile(block, "README.md", "exec"), {})
    out = capsys.readouterr().out
    found = re.search(r"t = ([0-9.]+) s, v = \[", out)
    assert found and abs(float(found.group(1)) - 3.0) < 0.01


def test_the_readme_is_short_and_its_links_resolve():
    assert len(README.splitlines()) < 200
    assert "drs-smoother demo" in README and "pytest -q" in README
    pages = [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))
    for page in pages:
        for target in re.findall(r"\]\(([^)#\s]+)\)", page.read_text()):
            if target.startswith("http"):
                continue
            assert (page.parent / target).exists(), f"{page.name}: link to {target} does not resolve"


def test_pyproject_installs_every_package_folder():
    """A fresh `pip install .` (not the editable one) gets every subpackage: each folder with an __init__.py
    is listed in pyproject's packages."""
    import tomllib
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    folders = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "drs_smoother").rglob("__init__.py")}
    assert folders - listed == set()
