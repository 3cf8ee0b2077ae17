"""MkDocs hook: the repository's README and benchmark results as pages of the site.

The project's README (the user's guide) and ``benchmarks/RESULTS.md`` live outside
``docs/``; they are added to the site as ``guide.md`` and ``results.md`` (with the benchmark
figures), and every relative link between these files and the pages of ``docs/`` is
rewritten to the page it points to, so that the files read the same on the repository and
on the site. A link to a file that is on neither stays as it is, and ``mkdocs build
--strict`` reports it.
"""

from __future__ import annotations

import posixpath
import re
from pathlib import Path

from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parent.parent

# repository path → path on the site, for the files outside docs/
EXTRA = {"README.md": "guide.md", "benchmarks/RESULTS.md": "results.md"}
FIGURES = "benchmarks/figures"

_LINK = re.compile(r"(\]\()([^)\s#]+)(#[^)\s]*)?(\))")


def _repo_path(src_uri: str) -> str:
    for repo, site in EXTRA.items():
        if src_uri == site:
            return repo
    return f"docs/{src_uri}"


def _site_path(repo_path: str) -> str | None:
    if repo_path in EXTRA:
        return EXTRA[repo_path]
    if repo_path.startswith(f"{FIGURES}/"):
        return "figures/" + repo_path[len(FIGURES) + 1:]
    if repo_path.startswith("docs/"):
        return repo_path[len("docs/"):]
    return None


def on_files(files: Files, config) -> Files:
    for repo, site in EXTRA.items():
        files.append(File.generated(config, site, abs_src_path=str(ROOT / repo)))
    for png in sorted((ROOT / FIGURES).glob("*.png")):
        files.append(File.generated(config, f"figures/{png.name}", abs_src_path=str(png)))
    return files


def on_page_markdown(markdown: str, page, config, files: Files) -> str:
    here = _repo_path(page.file.src_uri)

    def rewrite(m: re.Match[str]) -> str:
        target = m.group(2)
        if "://" in target or target.startswith(("/", "mailto:")):
            return m.group(0)
        repo = posixpath.normpath(posixpath.join(posixpath.dirname(here), target))
        site = _site_path(repo)
        if site is None:
            return m.group(0)
        rel = posixpath.relpath(site, posixpath.dirname(page.file.src_uri) or ".")
        return f"{m.group(1)}{rel}{m.group(3) or ''}{m.group(4)}"

    return _LINK.sub(rewrite, markdown)
