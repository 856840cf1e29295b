"""The two writers of a report's :class:`~ast_toolkit.analysis.tables.Page`: Markdown (``summary.md``)
and a self-contained HTML page (``index.html``, figures inline).

Both write the same tables and texts; the page adds the figures and what it says about them.
Each escapes every span for its format:

* HTML: every span :func:`html.escape`-d (quotes too), code in ``<code>``;
* Markdown: text HTML-escaped (Markdown viewers render HTML) with ``|`` escaped (it would end a
  table cell); code in a code span, a backtick in it made ``'`` (it would end the span), ``|``
  escaped inside a table (GFM splits cells first); line breaks in a span made spaces (they would
  end a table row or a heading); a code block fenced by more backticks than it holds.
"""

from __future__ import annotations

import base64
import html
import re

from ast_toolkit.analysis.figures import COLORS, Figure
from ast_toolkit.analysis.tables import MechanismSection, Page, Span, Table, Text

# -- Markdown -----------------------------------------------------------------------------------


def _one_line(value: str) -> str:
    return re.sub(r"\r\n?|\n", " ", value)


def _md(value: str) -> str:
    return _one_line(html.escape(value, quote=False).replace("|", "\\|"))


def _md_span(span: Span, in_table: bool = False) -> str:
    if span.kind == "code":
        inner = _one_line(span.text.replace("`", "'"))
        return f"`{inner.replace('|', chr(92) + '|') if in_table else inner}`"
    if span.kind == "link":
        target = span.href.replace("<", "%3C").replace(">", "%3E")
        return f"[{_md(span.text)}](<{_one_line(target)}>)"
    return _md(span.text)


def _md_text(text: Text) -> str:
    return "".join(_md_span(s) for s in text)


def _md_table(table: Table) -> list[str]:
    lines = [f"## {_md(table.title)}", ""]
    for paragraph in table.intro:
        lines += [_md_text(paragraph), ""]
    lines += ["| " + " | ".join(_md(h) for h in table.headers) + " |", "|" + "---|" * len(table.headers)]
    lines += ["| " + " | ".join(_md_span(c, in_table=True) for c in row) + " |" for row in table.rows]
    lines.append("")
    for paragraph in table.notes:
        lines += [_md_text(paragraph), ""]
    return lines


def _md_mechanism(m: MechanismSection) -> list[str]:
    fence = "`" * max(3, 1 + max((len(run) for c in m.commands for run in re.findall("`+", c)), default=0))
    lines = [f"### {_md(m.title)}", "", _md(m.explanation), ""]
    for line in m.lines:
        lines += [_md_text(line), ""]
    return [*lines, fence, *m.commands, fence, ""]


def render_markdown(page: Page) -> str:
    """``summary.md``: the page's tables and texts, without its figures."""
    sc = page.scenario
    lines = [f"# Failure report: {_md(sc.name)}", ""]
    if sc.description:
        lines += [_md(sc.description), ""]
    lines += [f"Monitor: trip when d = |δq_COM − δq_MON| > {sc.monitor.threshold_deg:g} deg for "
              f"{sc.monitor.confirm_frames} consecutive frames of {sc.fcc.frame_s * 1000:g} ms; MON samples up to "
              f"{sc.fcc.max_delay_s * 1000:g} ms after COM.", ""]
    lines += _md_table(page.tested) + _md_table(page.found)
    if page.requirements is not None:
        lines += _md_table(page.requirements)
    lines += ["## Failure mechanisms", "", _md_text(page.mechanisms_intro), ""]
    if page.facts_note:
        lines += [_md_text(page.facts_note), ""]
    for m in page.mechanisms:
        lines += _md_mechanism(m)
    lines += _md_table(page.failures)
    lines += ["## PCA views", "", *(f"- {_md_text(v.text)}" for v in page.pca)]
    return "\n".join(lines) + "\n"


# -- HTML ---------------------------------------------------------------------------------------


_CSS = """body{font-family:sans-serif;font-size:16px;max-width:1000px;margin:2em auto;padding:0 8px;color:#222;
line-height:1.4}table{border-collapse:collapse;margin:1em 0;font-size:14px}
td,th{border:1px solid #ccc;padding:4px 8px;text-align:left}th{background:#f3f3f3;position:sticky;top:0}
code,pre{background:#f6f6f6;padding:2px 4px}pre{padding:8px;overflow-x:auto}
.fig{margin:0.5em 0}.fig img{max-width:100%;height:auto}h2{border-bottom:1px solid #ddd;padding-bottom:4px}
.mech{border-left:6px solid #999;padding-left:10px;margin:1em 0}.scroll{max-height:32em;overflow-y:auto}
.note{background:#fff6dd;padding:6px 10px}"""


def _e(value: object) -> str:
    return html.escape(str(value), quote=True)


def _html_span(span: Span) -> str:
    if span.kind == "code":
        return f"<code>{_e(span.text)}</code>"
    if span.kind == "link":
        return f'<a href="{_e(span.href)}">{_e(span.text)}</a>'
    return _e(span.text)


def _html_text(text: Text) -> str:
    return "".join(_html_span(s) for s in text)


def _html_table(table: Table, scroll: bool = False) -> str:
    rows = ["<tr>" + "".join(f"<th>{_e(h)}</th>" for h in table.headers) + "</tr>"]
    rows += ["<tr>" + "".join(f"<td>{_html_span(c)}</td>" for c in row) + "</tr>" for row in table.rows]
    body = "<table>" + "\n".join(rows) + "\n</table>"
    return (f"<h2>{_e(table.title)}</h2>" + "".join(f"<p>{_html_text(p)}</p>" for p in table.intro)
            + (f"<div class='scroll'>{body}</div>" if scroll else body)
            + "".join(f"<p>{_html_text(p)}</p>" for p in table.notes))


def _img(figures: dict[str, Figure], name: str, alt: str) -> str:
    fig = figures[name]
    b64 = base64.b64encode(fig.png).decode("ascii")
    return (f'<div class="fig"><img alt="{_e(alt)}" style="width:{fig.css_width_px}px" '
            f'src="data:image/png;base64,{b64}"></div>')


def _html_mechanism(m: MechanismSection, figures: dict[str, Figure]) -> list[str]:
    parts = [f"<div class='mech' style='border-color:{COLORS[m.group]}'><h3>{_e(m.title)}</h3>"
             f"<p><em>{_e(m.explanation)}</em></p><p>{'<br>'.join(_html_text(line) for line in m.lines)}</p>"
             f"<pre>{_e(chr(10).join(m.commands))}</pre>"]
    if m.figure:
        parts.append(_img(figures, m.figure, m.figure_alt))
    return [*parts, "</div>"]


def render_html(page: Page, figures: dict[str, Figure]) -> str:
    """``index.html``: the page's tables and texts, and ``figures`` (by name) inline as PNG."""
    sc = page.scenario
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>Failure report: {_e(sc.name)}</title>"
             f"<style>{_CSS}</style></head><body>", f"<h1>Failure report: {_e(sc.name)}</h1>"]
    if sc.description:
        parts.append(f"<p>{_e(sc.description)}</p>")
    parts += [f"<p>Monitor: trip when d = |&delta;q<sub>COM</sub> &minus; &delta;q<sub>MON</sub>| &gt; "
              f"{sc.monitor.threshold_deg:g}&deg; for {sc.monitor.confirm_frames} consecutive frames of "
              f"{sc.fcc.frame_s * 1000:g} ms; MON samples up to {sc.fcc.max_delay_s * 1000:g} ms after COM.</p>",
              _html_table(page.tested) + _html_table(page.found),
              _img(figures, "oracle_counts", "episodes per oracle"),
              _img(figures, "learning_curves", "learning curves")]
    if page.requirements is not None:
        parts.append(_html_table(page.requirements))
    parts.append(f"<h2>Failure mechanisms</h2><p>{_html_text(page.mechanisms_intro)}</p>")
    if page.facts_note:
        parts.append(f"<p class='note'>{_html_text(page.facts_note)}</p>")
    for m in page.mechanisms:
        parts += _html_mechanism(m, figures)
    parts.append(_html_table(page.failures, scroll=True))
    parts.append("<h2>PCA views</h2><p>One point per saved episode (action spectra) and twenty per saved "
                 "episode (its frames of largest d), coloured by the mechanism of its failure; episodes saved "
                 "as the best of a generation without failing are grey. Points close together attacked the "
                 "same way. The axes name the largest loadings of each component (on standardised "
                 "features).</p>")
    for v in page.pca:
        if v.figure is None:
            parts.append(f"<p><em>{_html_text(v.text)}</em></p>")
        else:
            parts += [f"<p>{_html_text(v.text)}</p>", _img(figures, v.figure, v.title)]
    parts.append("<p>The data behind every figure is in <code>data/</code> beside this page.</p></body></html>")
    return "\n".join(parts)
