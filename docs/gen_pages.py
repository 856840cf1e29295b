"""Pages generated at build time (mkdocs-gen-files), so that they cannot drift from the code.

- ``reference/``: one API page per public module of ``ast_toolkit``, found by walking the package
  (mkdocstrings renders its docstrings), and the section's navigation (``SUMMARY.md``).
- ``attackers.md``: the marker ``<!-- generated: attackers -->`` becomes the table of the attacker
  registry (what ``ast-toolkit agents`` prints), each attacker linked to its API page.
- ``scenario-keys.md``: the marker ``<!-- generated: default-scenario -->`` becomes the documented
  default scenario, written from the scenario models (what ``ast-toolkit scenario init`` writes).
- ``reference-data/``: the measurements of ``reports/benchmarks/``, and ``reference-report/`` and
  ``reference-report-curiosity_es/``: the reference reports, copied so that the pages can link to them.
"""

from __future__ import annotations

import inspect
import shutil
from pathlib import Path

import mkdocs_gen_files

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
PACKAGE = ROOT / "ast_toolkit"


def module_page(module: str) -> str:
    """The API page of a dotted module name, relative to the docs root."""
    parts = module.split(".")
    if (PACKAGE.parent.joinpath(*parts) / "__init__.py").exists():
        return Path("reference", *parts, "index.md").as_posix()
    return Path("reference", *parts).with_suffix(".md").as_posix()


def api_reference() -> None:
    nav = mkdocs_gen_files.Nav()
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__main__" or any(p.startswith("_") and p != "__init__" for p in parts):
            continue
        if parts[-1] == "__init__":
            parts = parts[:-1]
        page = module_page(".".join(parts))
        nav[tuple(parts)] = Path(page).relative_to("reference").as_posix()
        with mkdocs_gen_files.open(page, "w") as f:
            f.write(f"::: {'.'.join(parts)}\n")
    with mkdocs_gen_files.open("reference/SUMMARY.md", "w") as f:
        f.writelines(nav.build_literate_nav())


def fill(page: str, marker: str, text: str) -> None:
    source = (DOCS / page).read_text()
    tag = f"<!-- generated: {marker} -->"
    if tag not in source:
        raise RuntimeError(f"docs/{page}: the marker {tag} is missing")
    with mkdocs_gen_files.open(page, "w") as f:
        f.write(source.replace(tag, text))


def cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def attackers_table() -> str:
    from ast_toolkit.agents import AGENTS
    from ast_toolkit.agents.base import default_text

    rows = ["| name | method | default policy | hyper-parameters (defaults) |", "|---|---|---|---|"]
    for name in sorted(AGENTS):
        cls = AGENTS[name]
        module = inspect.getmodule(cls)
        summary = (module.__doc__ or "").strip().splitlines()[0]
        params = ", ".join(f"`{k}` ({default_text(v)})" for k, v in cls.Config.model_fields.items())
        link = f"[`{name}`]({module_page(module.__name__)})"
        rows.append(f"| {link} | {cell(summary)} | `{cls.default_policy}` | {cell(params)} |")
    return "\n".join(rows)


def default_scenario() -> str:
    from ast_toolkit.scenario import default_scenario_toml

    return f"```toml\n{default_scenario_toml()}```"


def copy_tree(src: Path, dest: str) -> None:
    for path in sorted(p for p in src.rglob("*") if p.is_file()):
        with path.open("rb") as src_file, mkdocs_gen_files.open(f"{dest}/{path.relative_to(src).as_posix()}", "wb") as f:
            shutil.copyfileobj(src_file, f)


api_reference()
fill("attackers.md", "attackers", attackers_table())
fill("scenario-keys.md", "default-scenario", default_scenario())
copy_tree(ROOT / "reports" / "benchmarks", "reference-data")
copy_tree(ROOT / "reports" / "a320_landing-portfolio", "reference-report")
copy_tree(ROOT / "reports" / "a320_landing-curiosity_es", "reference-report-curiosity_es")
