"""``biggrasp replay``: what a recorded run was and what it did, from its MCAP record alone.

Registered by ``biggrasp.cli.main`` (``app.command()(replay)``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any, Optional

import typer
from rich.console import Console

out = Console()
err = Console(stderr=True)

CONFIG_LINES = 12  # config fields shown in the summary (--json has them all)
SHOWN_VERSIONS = ("biggrasp", "python", "numpy", "warp-lang", "torch", "mcap", "sapien", "pin")


def _config_lines(config: dict[str, Any], prefix: str = "") -> list[str]:
    """``key: value`` per scalar leaf of the config, nested keys joined by '.'."""
    lines = []
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            lines.extend(_config_lines(value, name + "."))
        elif isinstance(value, list) and len(value) > 6:
            lines.append(f"{name}: [{len(value)} items]")
        else:
            lines.append(f"{name}: {json.dumps(value)}")
    return lines


def _warning(replay) -> str | None:
    """One line when the record was not read to its end: cut short, or damaged."""
    summary = replay.summary
    if replay.damage is not None:
        return f"warning: {replay.damage}; replayed what came before the damage"
    if summary.truncated:  # `open_replay` refuses a record with no complete message
        return (f"warning: {summary.path} is cut short at byte {summary.size_bytes} (no valid MCAP footer: the run crashed or the copy is "
                f"partial); replayed up to its last complete chunk: {summary.message_count} messages")
    return None


def _print_summary(summary, shown_rows: int, total_rows: int) -> None:
    from rich.table import Table
    from rich.text import Text

    table = Table(show_header=False, box=None, title=f"run record {summary.path}", title_justify="left")
    table.add_column(style="bold")
    table.add_column(overflow="fold")
    status = summary.status + (" (record cut short)" if summary.truncated else "")
    if summary.error:
        status += f": {summary.error}"
    duration = f"{summary.duration_s:.3f} s" if summary.duration_s is not None else "unknown"
    if summary.status == "unfinished" and summary.duration_s is not None:
        duration += " (span of its recorded messages)"
    rows = [
        ("command", summary.command or "unknown (no /run/info)"),
        ("argv", " ".join(summary.argv) or "-"),
        ("seed", str(summary.seed)),
        ("status", status),
        ("duration", duration),
        ("started", f"{summary.start_time or '-'} on {summary.hostname or '-'}"),
        ("versions", ", ".join(f"{k} {summary.versions[k]}" for k in SHOWN_VERSIONS if summary.versions.get(k)) or "-"),
        ("record", f"{summary.size_bytes} bytes, {summary.message_count} messages on {len(summary.topics)} topics, "
                   f"format {summary.format_version}, written by {summary.writer or 'unknown'}"),
    ]
    config = _config_lines(summary.config)
    shown = config[:CONFIG_LINES]
    more = f" (+{len(config) - CONFIG_LINES} more: --json)" if len(config) > CONFIG_LINES else ""
    rows.append(("config", "\n".join(shown) + more if shown else "-"))
    for key, value in rows:
        table.add_row(key, Text(value))
    out.print(table)
    if total_rows > shown_rows:
        out.print(f"timeline: the first {shown_rows} of {total_rows} steps (--rows 0 shows all)")


def replay(
    record: Annotated[Path, typer.Argument(help="run record (.mcap) written by a biggrasp command")],
    as_json: Annotated[bool, typer.Option("--json", help="print the summary and the timeline as JSON")] = False,
    rows: Annotated[int, typer.Option("--rows", help="timeline rows to print (0: all)", min=0, max=10_000_000)] = 200,
    export: Annotated[Optional[Path], typer.Option("--export", help="folder for a PNG per recorded image and map, a contact sheet, a GIF per pick attempt and index.json")] = None,
    resimulate: Annotated[bool, typer.Option("--resimulate", help="re-run a scene, render, label, demo or pick record from the record alone and report per step (per pick attempt) whether every output is identical (exit 1 when one differs)")] = False,
) -> None:
    """Replay a run record: what the run was (command, config, versions, seed, duration, status) and its timeline.

    A record cut short by a crash replays up to its last complete chunk, with a warning; one cut before its first
    message was complete is refused.
    """
    from biggrasp.record.replay import open_replay
    from biggrasp.record.timeline import timeline

    if export is not None:
        from biggrasp.cli.checks import check_output_dir

        check_output_dir(export, "--export")
    run = open_replay(record)
    timeline_rows = list(timeline(run))
    warning = _warning(run)
    if warning is not None:
        err.print(warning, highlight=False, soft_wrap=True, markup=False)
    exported = None
    if export is not None:
        from biggrasp.record.export import export_pictures

        with err.status(f"exporting pictures to {export}"):
            exported = export_pictures(run, export)
    checks = None
    if resimulate:
        from biggrasp.record.resimulate import resimulate as rerun

        with err.status("re-running the recorded steps"):
            checks = rerun(run)
    differ = [c for c in checks or [] if not c.identical]
    if as_json:
        document: dict[str, Any] = {"summary": run.summary.as_json(), "complete": warning is None, "warning": warning,
                                    "timeline": [r.as_json() for r in timeline_rows]}
        if checks is not None:
            document["resimulate"] = {"identical": not differ, "steps": [c.as_json() for c in checks]}
        if exported is not None:
            document["export"] = {"folder": str(export), "pictures": len(exported.files), "animations": [str(a) for a in exported.animations],
                                  "contact_sheet": str(exported.sheet) if exported.sheet else None, "notes": exported.notes}
        print(json.dumps(document))
        if differ:
            raise typer.Exit(1)
        return
    shown = timeline_rows if rows == 0 else timeline_rows[:rows]
    _print_summary(run.summary, len(shown), len(timeline_rows))
    from rich.table import Table
    from rich.text import Text

    table = Table(title="timeline", title_justify="left")
    table.add_column("t (s)", justify="right")
    table.add_column("topic")
    table.add_column("what", overflow="fold")
    for row in shown:
        table.add_row("-" if row.t_s is None else f"{row.t_s:.3f}", Text(row.topic), Text(row.text))
    out.print(table)
    if exported is not None:
        out.print(f"{len(exported.files)} pictures in {export}" + (f", contact sheet {exported.sheet}" if exported.sheet else "")
                  + (f", {len(exported.animations)} pick animations" if exported.animations else "") + f", index {exported.index}",
                  highlight=False, soft_wrap=True)
        for note in exported.notes:
            out.print(f"note: {note}", highlight=False, soft_wrap=True)
    if checks is not None:
        _print_checks(checks)
        if differ:
            err.print(f"{len(differ)} of {len(checks)} re-run steps differ from the record", highlight=False, soft_wrap=True)
            raise typer.Exit(1)


def _print_checks(checks) -> None:
    from rich.table import Table
    from rich.text import Text

    table = Table(title="re-run from the record", title_justify="left")
    for column in ("step", "what", "outputs", "identical", "differences"):
        table.add_column(column)
    for check in checks:
        outputs = len(check.comparisons)
        same = sum(c.identical for c in check.comparisons)
        differences = "; ".join(f"{c.name}: {c.detail}" for c in check.comparisons if not c.identical) or "-"
        table.add_row(str(check.step), Text(check.what), f"{same}/{outputs}", "yes" if check.identical else "NO", Text(differences))
    out.print(table)
