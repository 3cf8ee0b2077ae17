"""``summary.html``: one self-contained page (figures inlined as base64 PNG, no scripts, no
network) with the campaign, its success rate, the statistics, the worst and the failed
runs with the command that reproduces each, and the figures."""

from __future__ import annotations

import base64
import html
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["render_summary_html"]

_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em; color: #222; max-width: 80em; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th { background: #f0f0f0; } td.l, th.l { text-align: left; }
code { background: #f4f4f4; padding: 0.1em 0.3em; font-size: 0.85em; word-break: break-all; }
img { max-width: 100%; border: 1px solid #ddd; margin: 0.5em 0; }
.bad { color: #b00; } .good { color: #070; }
"""


def _e(v: Any) -> str:
    return html.escape(str(v))


def _num(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.4g}"
    return _e(v)


def _img(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img alt="{_e(path.name)}" src="data:image/png;base64,{data}">'


def render_summary_html(summary: dict[str, Any], figures: Sequence[Path]) -> str:
    """The page for ``summary`` (the content of ``summary.json``) and the PNGs ``figures``."""
    s = summary
    c = s["campaign"]
    rate = s["success_rate"]
    ci = s["success_rate_ci95"]
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>flatfloor campaign: {_e(c['scenario'])}</title>",
        f"<style>{_CSS}</style></head><body>",
        f"<h1>Monte Carlo campaign: {_e(c['scenario'])}</h1>",
        "<table>",
        f'<tr><th class="l">runs</th><td class="l">{s["finished"]} finished of {s["runs"]}'
        f" ({s['errors']} ended in an error)</td></tr>",
        f'<tr><th class="l">campaign seed</th><td class="l">{_e(c["seed"])}</td></tr>',
        f'<tr><th class="l">fingerprint</th><td class="l"><code>{_e(c["fingerprint"])}'
        "</code></td></tr>",
        '<tr><th class="l">dispersions</th><td class="l">'
        + ("<br>".join(f"<code>{_e(d)}</code>" for d in c["dispersions"]) or "none")
        + "</td></tr>",
        '<tr><th class="l">success criteria</th><td class="l">'
        + (" and ".join(f"<code>{_e(x)}</code>" for x in s["criteria"])
           or "none (success: no error)")
        + "</td></tr>",
    ]
    if rate is not None:
        cls = "good" if rate >= 0.95 else "bad"
        parts.append(
            f'<tr><th class="l">success rate</th><td class="l {cls}"><b>{rate:.1%}</b> '
            f"({s['successes']} of {s['finished']}; 95 % interval {ci[0]:.1%} – {ci[1]:.1%})"
            "</td></tr>"
        )
    for crit, r in s["criterion_pass_rate"].items():
        parts.append(f'<tr><th class="l"><code>{_e(crit)}</code></th>'
                     f'<td class="l">{_num(r if r is None else f"{r:.1%}")}</td></tr>')
    parts.append("</table>")

    parts.append("<h2>Statistics</h2><table><tr><th class='l'>metric</th>"
                 + "".join(f"<th>{h}</th>" for h in
                           ("count", "mean", "std", "median", "p95", "best", "worst",
                            "worst run"))
                 + "</tr>")
    for k, st in s["metrics"].items():
        parts.append(
            f"<tr><td class='l'>{_e(k)}</td>"
            + "".join(f"<td>{_num(st[x])}</td>" for x in
                      ("count", "mean", "std", "median", "p95", "best", "worst", "worst_run"))
            + "</tr>"
        )
    parts.append("</table>")

    notable = s.get("notable_runs", [])
    if notable:
        parts.append("<h2>Worst and failed runs</h2><table><tr><th>run</th><th class='l'>why"
                     "</th><th class='l'>reproduce</th></tr>")
        for r in notable:
            parts.append(f"<tr><td>{r['run']}</td><td class='l'>{_e(r['why'])}</td>"
                         f"<td class='l'><code>{_e(r['reproduce'])}</code></td></tr>")
        parts.append("</table>")

    if figures:
        parts.append("<h2>Figures</h2>")
        parts.extend(_img(p) for p in figures)
    parts.append(
        "<p><small>Per-run table: <code>runs.csv</code>; statistics: "
        "<code>summary.json</code>; journal: <code>runs.jsonl</code>.</small></p>"
    )
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
