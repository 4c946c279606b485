"""The published results pages (docs/results/*/README.md) in their three parts: a declaration that
matches its committed digest, generated blocks that are the files they name, and typed parts
that hold no figure the experiment's generated files, its records of what ran or its
declaration do not."""

from __future__ import annotations

from pathlib import Path

import pytest

from safex_cli.report.page import (
    declaration_digest,
    fill,
    generated,
    numbers,
    parts,
    unbacked,
)

ROOT = Path(__file__).parents[1]
RESULTS = ROOT / "docs" / "results"
PAGES = sorted(RESULTS.glob("*/README.md"))
# what an experiment's folder holds that its tools wrote: its reports, tables, cell pages and
# sitting log, and the records of what ran (each run's config.json, a grid's file)
GENERATED = (".md", ".csv")
RECORDS = ("config.json", "grid.toml", "rule.json")


def sources(folder: Path, page: Path) -> list[str]:
    """The texts a page's typed figures may come from."""
    out = []
    for f in sorted(folder.rglob("*")):
        if not f.is_file() or f == page:
            continue
        in_runs = "runs" in f.relative_to(folder).parts
        if (f.suffix in GENERATED and not in_runs and f.name != "README.md") or f.name in RECORDS:
            out.append(f.read_text())
    return out


def test_the_figure_check_reads_printed_precision():
    """0.81 is not 0.8047; 1101-1102 is not 1100/1101; a date, a time, code and a link are not
    figures."""
    typed = "from 0.54 to 0.81; at episode 1101-1102 on 2026-12-24 at 10:06 (`--looks 3,5,8`)"
    assert numbers("see [x](cells/a-1.md) on 2026-12-24T10:06:00Z") == []
    assert unbacked(typed, ["0.54 0.8047 1100 1101"]) == ["0.81", "1102"]
    assert unbacked("+52.1% [-35.5%, +258.7%], 1,788 characters", ["52.12 -35.46 258.7 1788"]) == []


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.parent.name)
def test_every_typed_figure_of_a_results_page_is_in_its_generated_files(page):
    declaration, typed = parts(page.read_text(), page)
    missing = unbacked(typed, [declaration, *sources(page.parent, page)])
    assert not missing, f"{page}: typed figures no generated file holds: {missing}"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.parent.name)
def test_every_results_page_has_generated_results_and_a_frozen_declaration_if_any(page, tmp_path):
    """Each page has a generated block, each block is the file it names (as regenerate.sh left
    it), and a declared page's declaration matches its digest, amendments aside."""
    text = page.read_text()
    blocks = generated(text, page)
    assert blocks, f"{page} has no generated results block"
    copy = tmp_path / page.parent.name / "README.md"
    copy.parent.mkdir()
    copy.write_text(text)
    for name in blocks:
        target = copy.parent / name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes((page.parent / name).read_bytes())
    fill(copy)
    assert copy.read_text() == text, f"{page}: a block is not the file it names: run regenerate.sh"
    declaration, _ = parts(text, page)
    digest = page.parent / "declaration.sha256"
    if declaration:
        assert digest.is_file(), f"{page} declares, but has no declaration.sha256"
        assert declaration_digest(declaration) == digest.read_text().strip(), (
            f"{page}: its declaration differs from the one committed (only a dated "
            "'Amendment YYYY-MM-DD:' line may be added)"
        )
    else:
        assert not digest.exists(), f"{digest} freezes a page that declares nothing"


def test_a_changed_declaration_fails_its_digest_and_an_amendment_does_not():
    page = RESULTS / "paper-explore" / "README.md"
    declaration, _ = parts(page.read_text(), page)
    frozen = (page.parent / "declaration.sha256").read_text().strip()
    assert declaration_digest(declaration) == frozen
    changed = declaration.replace("looks at **3, 5 and 8", "looks at **3, 6 and 9", 1)
    assert changed != declaration and declaration_digest(changed) != frozen
    amended = declaration + "\n\nAmendment 2026-12-25: a later note,\nwith a second line.\n"
    assert declaration_digest(amended) == frozen
