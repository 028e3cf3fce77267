"""Report rendering: Markdown, self-contained HTML, CSV and Parquet. Rendering only, no computation.

A report is a title, a few metadata lines and an ordered list of :class:`ReportSection`. Each
section holds Markdown text, named tables (pandas DataFrames) and named figures (PNG files).
:func:`write_report` writes, into one output directory::

    report.md              Markdown; figures linked as figures/<name>.png, tables inline
    report.html            one self-contained file: the same content, figures embedded as
                           base64 PNG (<img src="data:image/png;base64,...">), no external links
    tables/<name>.csv      every table of every section, as CSV ...
    tables/<name>.parquet  ... and as Parquet (same columns, same rows)
    figures/<name>.png     every figure (copied there unless it already is there)

Every file is written atomically (:func:`cbm_common.atomic_output`: temporary file, then rename),
so a failed run never leaves a half-written file. :func:`analysis.studies.reproduce.reproduce` also builds the
whole directory under a temporary name and renames it at the end.

Extension point
---------------
Other studies add their results to a report by handing over a :class:`ReportSection`::

    ReportSection(
        title="Sensor quality",
        markdown="The cost rate of each policy as the sensor noise grows ...",
        tables={"sensor_quality": frame},                # saved as tables/sensor_quality.{csv,parquet}
        figures={"sensor_quality": Path("noise.png")},   # embedded in report.html
    )

Table and figure names must be unique across the report and use only ``[A-Za-z0-9_-]``. A table
may have a *display* version (``display={"name": formatted_frame}``): the report shows that one
(for example ``5.665 ± 0.012`` strings), while the CSV/Parquet files keep the numeric frame.

Markdown is turned into HTML by markdown-it-py (CommonMark plus tables); Markdown tables are
written by pandas' ``to_markdown`` (tabulate); HTML tables by ``DataFrame.to_html``.
"""

from __future__ import annotations

import base64
import html
import math
import re
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np
import pandas as pd

from cbm_common import InputError, atomic_output

__all__ = ["Report", "ReportSection", "format_value", "md_text", "render_html", "render_markdown", "write_report"]

_NAME = re.compile(r"^[A-Za-z0-9_-]+$")
#: Displayed cells smaller than this in magnitude are shown as 0 (round-off; the files keep the value).
ROUND_OFF = 1e-12


def _frozen_map(value: Mapping | None) -> Mapping:
    return MappingProxyType(dict(value or {}))


@dataclass(frozen=True)
class ReportSection:
    """One section of a report.

    Parameters
    ----------
    title:
        Section heading (plain text).
    markdown:
        Body text in Markdown (CommonMark with tables), shown before the tables and figures.
    tables:
        ``name -> DataFrame``; each is shown and saved as ``tables/<name>.csv`` and ``.parquet``.
    figures:
        ``name -> path of a PNG file``; each is embedded in the HTML and linked from the Markdown.
    display:
        Optional ``name -> DataFrame`` shown instead of ``tables[name]`` (formatted strings);
        the saved files always hold ``tables[name]``.
    captions:
        Optional ``name -> caption`` for tables and figures.
    """

    title: str
    markdown: str = ""
    tables: Mapping[str, pd.DataFrame] = field(default_factory=dict)
    figures: Mapping[str, Path] = field(default_factory=dict)
    display: Mapping[str, pd.DataFrame] = field(default_factory=dict)
    captions: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not str(self.title).strip():
            raise InputError("section.title", self.title, "must not be empty")
        for kind in ("tables", "figures", "display", "captions"):
            object.__setattr__(self, kind, _frozen_map(getattr(self, kind)))
        for name, frame in self.tables.items():
            _check_name(f"section[{self.title}].tables", name)
            if not isinstance(frame, pd.DataFrame):
                raise InputError(f"section[{self.title}].tables[{name}]", type(frame).__name__, "must be a DataFrame")
        for name in self.display:
            if name not in self.tables:
                raise InputError(f"section[{self.title}].display", name, "has no table of that name")
        for name in self.figures:
            _check_name(f"section[{self.title}].figures", name)
        object.__setattr__(self, "figures", MappingProxyType({k: Path(v) for k, v in self.figures.items()}))

    @property
    def anchor(self) -> str:
        """HTML id of the section (lower-case title, non-alphanumerics as ``-``)."""
        return re.sub(r"[^a-z0-9]+", "-", self.title.lower()).strip("-") or "section"


@dataclass(frozen=True)
class Report:
    """A whole report: ``title``, ``meta`` lines (``key -> value``, shown under the title), sections."""

    title: str
    sections: Sequence[ReportSection] = ()
    meta: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "sections", tuple(self.sections))
        object.__setattr__(self, "meta", _frozen_map(self.meta))
        for kind in ("tables", "figures"):
            seen: dict[str, str] = {}
            for sec in self.sections:
                for name in getattr(sec, kind):
                    if name in seen:
                        raise InputError(f"report.{kind}", name, f"used twice (sections {seen[name]!r}, {sec.title!r})")
                    seen[name] = sec.title

    def with_sections(self, *sections: ReportSection) -> Report:
        """A copy with ``sections`` appended."""
        return Report(self.title, (*self.sections, *sections), self.meta)


def _check_name(field_name: str, name: str) -> None:
    if not isinstance(name, str) or not _NAME.match(name):
        raise InputError(field_name, name, "names may only use letters, digits, '_' and '-'")


# ---------------------------------------------------------------------- formatting
def format_value(x: object, digits: int = 4) -> str:
    """Display form of one cell: floats with ``digits`` decimals (fewer for large values), NaN as '–'.

    Magnitudes below :data:`ROUND_OFF` are floating-point residue of sums that are exactly zero
    (e.g. ``-5e-18`` corrective replacements) and show as ``0``; other small values in ``e`` notation.
    """
    if x is None or x is pd.NA:
        return "–"
    if isinstance(x, (float, np.floating)):
        v = float(x)
        if math.isnan(v):
            return "–"
        if math.isinf(v):
            return "∞" if v > 0 else "−∞"
        if abs(v) < ROUND_OFF:
            v = 0.0
        if v != 0 and abs(v) < 10 ** (-digits):
            return f"{v:.2e}"
        d = digits if abs(v) < 100 else max(1, digits - 2)
        return f"{v:.{d}f}"
    if isinstance(x, (np.integer, np.bool_)):
        return str(x.item())
    return str(x)


def _display_frame(frame: pd.DataFrame) -> pd.DataFrame:
    out = frame.copy()
    for c in out.columns:
        out[c] = [format_value(v) for v in out[c].tolist()]
    return out


def _shown(section: ReportSection, name: str) -> pd.DataFrame:
    return _display_frame(section.display.get(name, section.tables[name]))


# ---------------------------------------------------------------------- Markdown
#: Characters of user text (state names, labels, titles) that Markdown reads as markup inside a line:
#: links and images (``[``, ``]``), emphasis and strike-through (``*``, ``~``), code, table cells (``|``) and
#: the escape itself; raw HTML (``<``, ``&``) is made inert by entities. (``_`` inside a word, ``-`` and
#: ``#`` inside a line are plain text in CommonMark: left as they are, so that ``p_H`` and ``-0.5`` read well.)
_MD_SPECIAL = re.compile(r"([\\`*\[\]|~])")
_CODE_SPAN = re.compile(r"(`+)(.+?)\1", re.S)


def md_text(text: object) -> str:
    """``text`` as literal Markdown text: HTML made inert (``<`` -> ``&lt;``, ``&`` -> ``&amp;``) and every
    Markdown character backslash-escaped, so that a state named ``<img src=x onerror=...>`` or
    ``[x](javascript:...)`` shows as those characters in any viewer, never as markup."""
    s = html.escape(str(text), quote=False)
    return _MD_SPECIAL.sub(r"\\\1", s).replace("\n", " ")


def _inert_html(markdown: str) -> str:
    """A section's Markdown with raw HTML made inert outside code spans (``<`` -> ``&lt;``): its prose
    may quote state names, and a viewer that renders inline HTML would otherwise run what they hold."""
    out, pos = [], 0
    for hit in _CODE_SPAN.finditer(markdown):
        out.append(markdown[pos:hit.start()].replace("<", "&lt;"))
        out.append(hit.group(0))
        pos = hit.end()
    out.append(markdown[pos:].replace("<", "&lt;"))
    return "".join(out)


def render_markdown(report: Report, figure_dir: str = "figures") -> str:
    """The report as Markdown; figures are linked as ``<figure_dir>/<name>.png``.

    Everything that comes from the user's files (titles, metadata, captions, table headers and cells)
    is escaped (:func:`md_text`), and raw HTML in the sections' prose is made inert, as ``report.html``
    escapes it."""
    lines = [f"# {md_text(report.title)}", ""]
    for k, v in report.meta.items():
        lines.append(f"- **{md_text(k)}**: {md_text(v)}")
    if report.meta:
        lines.append("")
    for sec in report.sections:
        lines += [f"## {md_text(sec.title)}", ""]
        if sec.markdown.strip():
            lines += [_inert_html(sec.markdown.strip()), ""]
        for name in sec.tables:
            if name in sec.captions:
                lines += [f"*{md_text(sec.captions[name])}*", ""]
            shown = _shown(sec, name)
            shown = shown.set_axis([md_text(c) for c in shown.columns], axis=1).map(md_text)
            align = ("left",) + ("right",) * (shown.shape[1] - 1)
            table = shown.to_markdown(index=False, disable_numparse=True, colalign=align)
            lines += [table, "", f"(`tables/{name}.csv`)", ""]
        for name in sec.figures:
            caption = sec.captions.get(name, name)
            lines += [f"![{md_text(caption)}]({figure_dir}/{name}.png)", ""]
    return "\n".join(lines).rstrip() + "\n"


# ---------------------------------------------------------------------- HTML
_CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 0; color: #1d2330;
       background: #f6f7f9; line-height: 1.45; }
main { max-width: 1080px; margin: 0 auto; padding: 24px 32px 48px; background: #fff; }
h1 { font-size: 1.7em; margin: 0.2em 0 0.3em; }
h2 { font-size: 1.3em; margin-top: 1.8em; border-bottom: 2px solid #dde2ea; padding-bottom: 4px; }
ul.meta { list-style: none; padding: 0; color: #4a5568; font-size: 0.92em; }
ul.meta li { display: inline-block; margin-right: 1.6em; }
nav.toc { font-size: 0.92em; background: #f0f3f7; padding: 8px 14px; border-radius: 6px; }
nav.toc a { margin-right: 1.2em; color: #2b5797; text-decoration: none; }
table { border-collapse: collapse; margin: 10px 0 4px; font-size: 0.88em; }
main th, main td { border: 1px solid #d5dbe4; padding: 3px 7px; text-align: right; }
main td { white-space: nowrap; }
main th { background: #eef2f7; vertical-align: bottom; }
table.cbm td:first-child, table.cbm th:first-child { text-align: left; }
table.cbm tbody tr:nth-child(even) { background: #fafbfc; }
.tablewrap { overflow-x: auto; }
p.caption { font-size: 0.88em; color: #4a5568; margin: 2px 0 14px; }
p.file { font-size: 0.78em; color: #8a94a6; margin: 0 0 16px; }
figure { margin: 14px 0; }
figure img { max-width: 100%; height: auto; border: 1px solid #e3e7ee; }
figcaption { font-size: 0.88em; color: #4a5568; }
code { background: #f0f3f7; padding: 0 3px; border-radius: 3px; }
"""

#: Sets ``data-images-ok`` on <body> once every <img> has decoded (naturalWidth > 0); used by the
#: browser test and harmless otherwise.
_SCRIPT = """
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var ok = imgs.every(function (im) { return im.complete && im.naturalWidth > 0; });
  document.body.setAttribute('data-images-total', String(imgs.length));
  document.body.setAttribute('data-images-decoded',
    String(imgs.filter(function (im) { return im.complete && im.naturalWidth > 0; }).length));
  document.body.setAttribute('data-images-ok', ok ? 'true' : 'false');
});
"""


def _markdown_to_html(text: str) -> str:
    from markdown_it import MarkdownIt

    return MarkdownIt("commonmark", {"html": False}).enable("table").render(text)


def _png_data_uri(path: Path) -> str:
    if not Path(path).is_file():
        raise InputError("report.figure", str(path), "file not found")
    data = Path(path).read_bytes()
    if not data.startswith(b"\x89PNG\r\n\x1a\n"):
        raise InputError("report.figure", str(path), "is not a PNG file")
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def render_html(report: Report) -> str:
    """The report as one self-contained HTML page (figures embedded as base64 PNG)."""
    esc = html.escape
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{esc(report.title)}</title>",
        f"<style>{_CSS}</style>",
        f"<script>{_SCRIPT}</script>",
        "</head><body><main>",
        f"<h1>{esc(report.title)}</h1>",
    ]
    if report.meta:
        items = "".join(f"<li><b>{esc(str(k))}</b>: {esc(str(v))}</li>" for k, v in report.meta.items())
        parts.append(f'<ul class="meta">{items}</ul>')
    if len(report.sections) > 1:
        links = "".join(f'<a href="#{s.anchor}">{esc(s.title)}</a>' for s in report.sections)
        parts.append(f'<nav class="toc">{links}</nav>')
    for sec in report.sections:
        parts.append(f'<section id="{sec.anchor}"><h2>{esc(sec.title)}</h2>')
        if sec.markdown.strip():
            parts.append(_markdown_to_html(sec.markdown))
        for name in sec.tables:
            if name in sec.captions:
                parts.append(f'<p class="caption">{esc(sec.captions[name])}</p>')
            table = _shown(sec, name).to_html(index=False, classes="cbm", border=0, escape=True)
            table = table.replace('<table class="dataframe cbm">', f'<table class="dataframe cbm" data-table="{name}">')
            parts.append(f'<div class="tablewrap">{table}</div>')
            parts.append(f'<p class="file">tables/{esc(name)}.csv · tables/{esc(name)}.parquet</p>')
        for name, path in sec.figures.items():
            caption = esc(sec.captions.get(name, name))
            parts.append(
                f'<figure><img src="{_png_data_uri(path)}" alt="{caption}" data-figure="{name}">'
                f"<figcaption>{caption}</figcaption></figure>"
            )
        parts.append("</section>")
    parts.append("</main></body></html>")
    return "\n".join(parts) + "\n"


# ---------------------------------------------------------------------- files
def write_report(report: Report, out_dir: str | Path) -> dict[str, Path]:
    """Write the report files into ``out_dir`` (which must exist); return ``{kind/name: path}``.

    Keys: ``"report.md"``, ``"report.html"``, ``"tables/<name>.csv"``, ``"tables/<name>.parquet"``,
    ``"figures/<name>.png"``. The Markdown and HTML are rendered before anything is written (a
    missing or non-PNG figure raises :class:`InputError` and leaves ``out_dir`` untouched); then
    each file is written atomically.
    """
    out = Path(out_dir)
    if not out.is_dir():
        raise InputError("--out", str(out), "directory does not exist")
    # render first: a bad figure or table fails here, before any file is written
    texts = {"report.md": render_markdown(report), "report.html": render_html(report)}
    written: dict[str, Path] = {}
    (out / "tables").mkdir(exist_ok=True)
    (out / "figures").mkdir(exist_ok=True)
    for sec in report.sections:
        for name, frame in sec.tables.items():
            for ext in ("csv", "parquet"):
                target = out / "tables" / f"{name}.{ext}"
                with atomic_output(target) as tmp:
                    if ext == "csv":
                        frame.to_csv(tmp, index=False)
                    else:
                        _parquet_safe(frame).to_parquet(tmp, index=False)
                written[f"tables/{name}.{ext}"] = target
        for name, path in sec.figures.items():
            target = out / "figures" / f"{name}.png"
            if Path(path).resolve() != target.resolve():
                with atomic_output(target) as tmp:
                    shutil.copyfile(path, tmp)
            written[f"figures/{name}.png"] = target
    for fname, text in texts.items():
        target = out / fname
        with atomic_output(target) as tmp:
            tmp.write_text(text, encoding="utf-8")
        written[fname] = target
    return written


def _parquet_safe(frame: pd.DataFrame) -> pd.DataFrame:
    """Object columns of mixed types become strings (Parquet needs one type per column)."""
    out = frame.copy()
    for c in out.columns:
        if out[c].dtype == object:
            kinds = {type(v) for v in out[c].dropna().tolist()}
            if len(kinds) > 1:
                out[c] = out[c].map(lambda v: None if v is None or (isinstance(v, float) and math.isnan(v)) else str(v))
    out.columns = [str(c) for c in out.columns]
    return out
