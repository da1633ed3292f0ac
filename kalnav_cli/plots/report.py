"""``report.html``: one self-contained page (figures as base64 PNG, inline CSS, no links)
holding the run summary, the health verdict when the run has one, notes on what is missing,
and every figure with its caption."""

import base64
import html
import math

from kalnav_cli.core.state import STATE_NAMES
from kalnav_cli.plots.units import display

_CSS = """
body { font-family: sans-serif; margin: 2em auto; max-width: 1100px; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: left; }
th { background: #eee; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
figure { margin: 1.5em 0; }
figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #444; }
.pass { color: #17702a; } .warn { color: #a86400; } .fail { color: #b00020; }
"""

#: Run-level keys of summary.json shown in the first table (other keys get their own sections).
RUN_KEYS = (
    ("t_start_s", "start (s)"),
    ("t_end_s", "end (s)"),
    ("duration_s", "duration (s)"),
    ("distance_m", "distance travelled, estimated (m)"),
    ("rows_read", "rows read"),
    ("state_rows", "state rows"),
    ("measurement_components", "measurement components"),
    ("accepted", "accepted"),
    ("rejected", "rejected"),
    ("duplicates", "duplicate rows"),
    ("sorted_rows_moved", "rows moved by --sort"),
)


def _text(value) -> str:
    """A value as escaped cell text: numbers to 4 significant digits, None as '-'."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}" if math.isfinite(value) else str(value)
    if isinstance(value, (list, tuple)):
        return ", ".join(_text(v) for v in value) or "-"
    if isinstance(value, dict):
        return ", ".join(f"{html.escape(str(k))}: {_text(v)}" for k, v in value.items()) or "-"
    return html.escape(str(value))


def _table(header, rows) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join(
        "<tr>" + "".join(
            f'<td class="num">{_text(c)}</td>' if isinstance(c, (int, float)) and not isinstance(c, bool)
            else f"<td>{_text(c)}</td>" for c in row
        ) + "</tr>"
        for row in rows
    )
    return f"<table><tr>{head}</tr>{body}</table>"


def _run_section(summary) -> str:
    rows = [(label, summary[key]) for key, label in RUN_KEYS if key in summary]
    if summary.get("silent_sensors"):
        rows.append(("sensors without readings", summary["silent_sensors"]))
    return "<h2>Run</h2>" + _table(("quantity", "value"), rows)


def _sensor_section(summary) -> str:
    sensors = summary.get("sensors", {})
    rows = [
        (name, s.get("type"), s.get("enabled"), s.get("rows"), s.get("accepted"), s.get("rejected") or "none",
         s.get("mean_nis"), s.get("nis_band_95"), s.get("nis_in_band"))
        for name, s in sensors.items()
    ]
    header = ("sensor", "type", "enabled", "rows", "components accepted", "rejected (reason: count)",
              "mean NIS", "95% band", "in band")
    return "<h2>Sensors</h2>" + _table(header, rows)


def _final_section(summary) -> str:
    state, sigma = summary.get("final_state", {}), summary.get("final_sigma", {})
    rows = []
    for name in STATE_NAMES:
        if name in state:
            unit, scale = display(name)
            value, spread = state[name], sigma.get(name)
            rows.append((f"{name} ({unit})", value * scale if value is not None else None,
                         spread * scale if spread is not None else None))
    return "<h2>Final state</h2>" + _table(("state", "estimate", "sigma"), rows)


def _verdict(value) -> str:
    text = _text(value)
    return f'<span class="{text}">{text}</span>' if text in ("pass", "warn", "fail") else text


def health_section(summary) -> str:
    """The health verdict of summary.json ``health`` as it is, or a line saying there is none."""
    if "health" not in summary:
        return "<h2>Health</h2><p>no health verdict in this run</p>"
    health = summary["health"]
    if not isinstance(health, dict):
        return f"<h2>Health</h2><p>{_text(health)}</p>"
    parts = [f"<h2>Health</h2><p>overall: <b>{_verdict(health.get('overall'))}</b></p>"]
    rows = []
    for name, sensor in (health.get("sensors") or {}).items():
        sensor = sensor if isinstance(sensor, dict) else {"verdict": sensor}
        findings = sensor.get("findings") or [{}]
        for finding in findings:
            finding = finding if isinstance(finding, dict) else {"message": finding}
            rows.append((name, _verdict(sensor.get("verdict")), finding.get("check"), finding.get("level"),
                         finding.get("message")))
    if rows:
        head = "".join(f"<th>{h}</th>" for h in ("sensor", "verdict", "check", "level", "message"))
        body = "".join(
            f"<tr><td>{_text(r[0])}</td><td>{r[1]}</td>" + "".join(f"<td>{_text(c)}</td>" for c in r[2:]) + "</tr>"
            for r in rows
        )
        parts.append(f"<table><tr>{head}</tr>{body}</table>")
    return "".join(parts)


def _list_section(title, items, empty) -> str:
    if not items:
        return f"<h2>{title}</h2><p>{empty}</p>"
    return f"<h2>{title}</h2><ul>" + "".join(f"<li>{_text(item)}</li>" for item in items) + "</ul>"


def _provenance(manifest) -> str:
    inputs = [(i.get("path"), i.get("rows"), (i.get("sha256") or "")[:16]) for i in manifest.get("inputs", [])]
    lines = (f"<p>kalnav {_text(manifest.get('kalnav_version'))}; config {_text(manifest.get('config_source'))}, "
             f"sha256 {_text((manifest.get('config_sha256') or '')[:16])}...</p>")
    return "<h2>Inputs</h2>" + lines + _table(("input", "rows", "sha256 (first 16)"), inputs)


def _figure(number, name, caption, png) -> str:
    data = base64.b64encode(png).decode("ascii")
    return (f'<figure id="{html.escape(name)}"><img alt="{html.escape(caption)}" '
            f'src="data:image/png;base64,{data}"><figcaption>Figure {number}. {html.escape(caption)} '
            f"({html.escape(name)})</figcaption></figure>")


def report_html(title: str, summary: dict, manifest: dict, figures, notes) -> str:
    """The report page.

    Parameters
    ----------
    title : str
        Page heading (the run folder's name).
    summary, manifest : dict
        ``summary.json`` and ``manifest.json`` of the run.
    figures : sequence of (file name, caption, PNG bytes)
    notes : sequence of str
        What is missing from the figures.

    Returns
    -------
    str
        A complete HTML document; deterministic for equal inputs.
    """
    body = [
        f"<h1>kalnav run report: {html.escape(title)}</h1>",
        _run_section(summary),
        health_section(summary),
        _sensor_section(summary),
        _final_section(summary),
        _list_section("Warnings", summary.get("warnings"), "no warnings"),
        _list_section("Missing from the figures", notes, "nothing missing"),
        _provenance(manifest),
        "<h2>Figures</h2>",
        *(_figure(i, name, caption, png) for i, (name, caption, png) in enumerate(figures, start=1)),
    ]
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>kalnav run report: {html.escape(title)}</title><style>{_CSS}</style></head>\n<body>\n"
        + "\n".join(body)
        + "\n</body></html>\n"
    )
