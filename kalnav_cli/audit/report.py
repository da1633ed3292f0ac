"""Markdown rendering of an audit result (:func:`kalnav_cli.audit.audit_logs`)."""

from kalnav_cli.audit.findings import LEVELS
from kalnav_cli.config.model import provenance

_HEADINGS = {"blocker": "Blockers", "warning": "Warnings", "info": "Info"}
#: Singular and plural of each level.
_NOUNS = {"blocker": ("blocker", "blockers"), "warning": ("warning", "warnings"), "info": ("info", "info")}


def audit_markdown(result: dict) -> str:
    """The audit as Markdown: inputs, the verdict line, a sensor table and the findings by level."""
    counts = result["counts"]
    verdict = ", ".join(f"{counts[level]} {_NOUNS[level][counts[level] != 1]}" for level in LEVELS)
    blocked = "fix the blockers before a replay" if counts["blocker"] else "nothing blocks a replay"
    lines = [
        "# kalnav audit",
        "",
        f"Logs: {', '.join(result['logs'])}; config: {provenance(result['config_source'], result['config_overrides'])}",
        "",
        f"**{verdict}** ({blocked})",
        "",
        "## Sensors",
        "",
        "| sensor | type | rows | readings | median interval (s) | rate (Hz) | 5% to 95% interval (s) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, s in result["sensors"].items():
        median = s["median_interval_s"]
        if median is None:
            shown = rate = spread = "-"
        else:
            shown, rate = f"{median:.4g}", f"{1.0 / median:.4g}"
            spread = f"{s['p5_interval_s']:.4g} to {s['p95_interval_s']:.4g}"
        disabled = " (disabled)" if not s["enabled"] else ""
        lines.append(f"| {name}{disabled} | {s['type']} | {s['rows']} | {s['readings']} | {shown} | {rate} "
                     f"| {spread} |")
    if not result["sensors"]:
        lines.append("| - | - | - | - | - | - | - |")
    lines += ["", "## Findings"]
    for level in LEVELS:
        mine = [f for f in result["findings"] if f["level"] == level]
        lines += ["", f"### {_HEADINGS[level]}", ""]
        lines += [f"- **{f['sensor'] or 'log'}** `{f['check']}`: {f['message']}" for f in mine] or ["- none"]
    return "\n".join(lines) + "\n"
