"""OUT/report.html of a batch run: one row per clip, a page to open in a browser (no bpy).
Kind, cycle, planar map and dark-blue share are those of the clip's own choice of controller;
Controllers lists every controller it holds (each with its maps in the clip's folder)."""

from __future__ import annotations

from html import escape

COLUMNS = (
    "Clip",
    "Source",
    "Action",
    "Status",
    "Kind",
    "Controllers",
    "Frames",
    "Contacts",
    "Cycle",
    "Planar map",
    "Dark blue",
    "Load s",
    "Analysis s",
    "Maps s",
    "Total s",
    "Message",
)
STYLE = """body{font:14px sans-serif;margin:1.5em}table{border-collapse:collapse}
td,th{border:1px solid #ccc;padding:3px 6px;text-align:left;vertical-align:middle}
tr.refused td{background:#fff4d6}tr.failed td,tr.not-done td{background:#fde2e2}
img{width:240px}"""


def _seconds(record: dict, name: str) -> str:
    value = record.get("timings_s", {}).get(name)
    return "" if value is None else "%.2f" % value


def _cells(r: dict) -> list[str]:
    """The row's cells as HTML."""
    ok = r["status"] == "ok"
    controllers = r.get("controllers", []) if ok else []
    planar = controllers[0]["maps"].get("planar") if controllers else None  # the clip's choice
    thumb = ""
    if planar:
        png = "%s/%s" % (r["clip"], planar["files"]["png"])
        thumb = '<img src="%s" alt="planar map of %s">' % (escape(png), escape(r["clip"]))
    contacts = r.get("contacts", {})
    return [
        escape(r["clip"]),
        escape(r["source"]),
        escape(r.get("action") or ""),
        escape(r["status"]),
        escape(r.get("kind", "")),
        ", ".join("%s %d-%d" % (c["kind"], *c["frames"]) for c in controllers),
        str(r.get("take_frames", "")),
        ", ".join("%s %d" % (side, n) for side, n in contacts.items()) if ok else "",
        "%d-%d" % tuple(r["frames"]) if ok else "",
        thumb,
        "%.0f %%" % (100 * planar["dark_blue_share"]) if planar else "",
        _seconds(r, "load"),
        _seconds(r, "analysis"),
        _seconds(r, "maps"),
        _seconds(r, "total"),
        escape(r.get("message", "")),
    ]


def report_html(records: list[dict], manifest: dict) -> str:
    counts = {}
    for r in records:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    summary = ", ".join("%d %s" % (n, status) for status, n in sorted(counts.items()))
    settings = manifest["settings"]
    head = "<tr>%s</tr>" % "".join("<th>%s</th>" % c for c in COLUMNS)
    rows = "\n".join(
        '<tr class="%s">%s</tr>'
        % (r["status"].replace(" ", "-"), "".join("<td>%s</td>" % c for c in _cells(r)))
        for r in records
    )
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>Mobility batch report</title>
<style>{STYLE}</style></head><body>
<h1>Mobility batch report</h1>
<p>{escape(manifest["folder"])}: {len(records)} clips ({escape(summary)}); maps:
{escape(", ".join(settings["maps"]) or "none")}; add-on {escape(manifest["addon_version"])}</p>
<table>
{head}
{rows}
</table></body></html>
"""
