"""``kalnav audit LOG...``: a pre-run look at logs (audit.audit_logs, then Markdown or JSON).

Exit status: 0 without blockers, 1 when the audit finds a blocker (or a config error stops it).
"""

import click

from kalnav_cli.cli.options import config_option, set_option


@click.command()
@click.argument("logs", nargs=-1, required=True, type=click.Path(dir_okay=False))
@config_option
@set_option
@click.option("--json", "as_json", is_flag=True, help="Print the audit as JSON instead of Markdown.")
@click.pass_context
def audit(ctx, logs, config_path, overrides, as_json):
    """Audit LOGS before a replay: rates, gaps, time order, duplicates, clock skew, stops,
    yaw-rate agreement, GPS jumps.

    No filter is run and no truth is needed. Findings are ranked blocker, warning, info, with
    their evidence. Exit status: 0 without blockers, 1 when there is one.
    """
    import json

    from kalnav_cli.audit import audit_logs, audit_markdown

    result = audit_logs(logs, config_path, overrides)
    click.echo(json.dumps(result, indent=2, allow_nan=False) if as_json else audit_markdown(result), nl=as_json)
    blockers = [f for f in result["findings"] if f["level"] == "blocker"]
    if blockers:
        checks = ", ".join(dict.fromkeys(f"{f['sensor'] or 'log'} {f['check']}" for f in blockers))
        click.echo(f"kalnav audit: {len(blockers)} blocker(s): {checks}", err=True)
        ctx.exit(1)
