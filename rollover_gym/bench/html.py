"""``report.html``: the run in one self-contained file a browser opens (no network, no
other files): the summary tables, the run's provenance, every plot and every video
embedded as data URIs (videos linked instead past :data:`EMBED_VIDEO_LIMIT_BYTES`)."""

from __future__ import annotations

import base64
import html
import json
import re
from pathlib import Path

from estimator.atomic import atomic_write_text

from .summary import summarise
from .video import list_videos

EMBED_VIDEO_LIMIT_BYTES = 40_000_000      # all videos together; beyond it they are linked
STYLE = """body{font-family:system-ui,sans-serif;margin:2em;max-width:1400px;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em;font-size:0.85em}
th,td{border:1px solid #bbb;padding:3px 6px;text-align:left}th{background:#eee}
tr:nth-child(even){background:#f7f7f7}figure{display:inline-block;margin:0.5em}
img{max-width:640px;border:1px solid #ddd}video{width:480px}code{background:#f2f2f2}
.meta{color:#555;font-size:0.85em}"""


def _inline(text: str) -> str:
    """Markdown inline marks of our summary (``code``, **bold**) on escaped text."""
    t = html.escape(text)
    t = re.sub(r"`([^`]+)`", r"<code>\1</code>", t)
    return re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", t)


def markdown_to_html(md: str) -> str:
    """The subset of Markdown ``summary.md`` uses: ``###`` headings, pipe tables, list
    items, paragraphs. Links (the video list) are handled by the report itself."""
    out: list[str] = []
    table: list[list[str]] = []

    def flush() -> None:
        if table:
            head, body = table[0], [r for r in table[1:] if not set("".join(r)) <= set("-: ")]
            out.append("<table><thead><tr>" + "".join(f"<th>{_inline(c)}</th>" for c in head)
                       + "</tr></thead><tbody>" + "".join(
                           "<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>"
                           for r in body) + "</tbody></table>")
            table.clear()
    for line in md.splitlines():
        if line.startswith("|"):
            table.append([c.strip() for c in line.strip().strip("|").split("|")])
            continue
        flush()
        if line.startswith("### "):
            out.append(f"<h3>{_inline(line[4:])}</h3>")
        elif line.startswith("- "):
            out.append(f"<p>• {_inline(line[2:])}</p>")
        elif line.strip():
            out.append(f"<p>{_inline(line)}</p>")
    flush()
    return "\n".join(out)


def _data_uri(path: Path, mime: str) -> str:
    return f"data:{mime};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _figures(out: Path) -> list[str]:
    plots = sorted((out / "plots").glob("*.png")) if (out / "plots").is_dir() else []
    order = {"accident": 0, "ltr": 1, "trajectory": 2}
    plots.sort(key=lambda p: (order.get(p.stem.split("_")[0], 3), p.stem))
    return [f'<figure><img alt="{html.escape(p.stem)}" src="{_data_uri(p, "image/png")}">'
            f"<figcaption>{html.escape(p.stem)}</figcaption></figure>" for p in plots]


def _videos(out: Path) -> list[str]:
    videos = list_videos(out)
    embed = sum(v.stat().st_size for v in videos) <= EMBED_VIDEO_LIMIT_BYTES
    items = []
    for v in videos:
        src = _data_uri(v, "video/mp4") if embed else f"videos/{html.escape(v.name)}"
        items.append(f'<figure><video controls muted preload="metadata" src="{src}"></video>'
                     f"<figcaption>{html.escape(v.stem)}</figcaption></figure>")
    return items


def _provenance(out: Path) -> str:
    try:
        m = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return ""
    git = m.get("git") or {}
    deps = ", ".join(f"{k} {v}" for k, v in (m.get("dependencies") or {}).items() if v)
    mach = m.get("machine", {})
    return (f'<p class="meta">{html.escape(str(m.get("date")))} · {m.get("jobs")} episodes in '
            f'{m.get("duration_s")} s · rollover_gym {html.escape(str(m.get("version")))} · '
            f'commit {html.escape(str(git.get("commit")))}{" (dirty)" if git.get("dirty") else ""}'
            f' · {html.escape(str(mach.get("platform")))}, {mach.get("cpus")} CPUs<br>'
            f"{html.escape(deps)}</p>")


def write_report(out: Path, rows: list[dict]) -> Path:
    """Write ``out/report.html`` from the rows and what the run put in ``out``."""
    out = Path(out)
    body = ["<h1>rollover_gym benchmark</h1>", _provenance(out),
            markdown_to_html(summarise(rows))]
    figs = _figures(out)
    if figs:
        body += ["<h2>Plots</h2>"] + figs
    vids = _videos(out)
    if vids:
        body += ["<h2>Videos</h2>"] + vids
    page = ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<title>rollover_gym benchmark</title><style>" + STYLE + "</style></head><body>\n"
            + "\n".join(body) + "\n</body></html>\n")
    path = out / "report.html"
    atomic_write_text(path, page)
    return path
