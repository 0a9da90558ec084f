"""``foodvision records``: query, report, migrate and catch up the results database."""

from __future__ import annotations

import json
import sys

import click

__all__ = ["records"]


def _engine(db: str):
    from foodvision.records.database import check_current, create_engine

    try:
        eng = create_engine(db)
        check_current(eng)
    except (ValueError, FileNotFoundError, ImportError) as exc:
        raise click.UsageError(f"--db: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - an unreachable server: say so, do not dump a traceback
        raise click.ClickException(f"--db: cannot open the results database: {type(exc).__name__}: "
                                   f"{str(exc).splitlines()[0] if str(exc) else ''}") from None
    return eng


@click.group()
def records() -> None:
    """Production records: the results database written by `walnut sort --db` and `rig inspect --db`."""


@records.command("query")
@click.option("--db", required=True, metavar="URL", help="Results database (SQLite path or postgresql:// URL).")
@click.option("--lot", default=None, help="Only this lot.")
@click.option("--from", "t_from", default=None, metavar="TIME",
              help="Only decisions at or after TIME (ISO 8601; UTC if no zone).")
@click.option("--to", "t_to", default=None, metavar="TIME",
              help="Only decisions before TIME (ISO 8601; UTC if no zone).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def query(db: str, lot: str | None, t_from: str | None, t_to: str | None, as_json: bool) -> None:
    """Counts by decision and reason, rates per hour, per lot and per line."""
    from foodvision.records.query import parse_time, query_records

    try:
        a, b = parse_time(t_from, "--from"), parse_time(t_to, "--to")
    except ValueError as exc:
        raise click.UsageError(str(exc)) from None
    eng = _engine(db)
    try:
        q = query_records(eng, lot=lot, t_from=a, t_to=b)
    except ValueError as exc:
        raise click.UsageError(str(exc)) from None
    finally:
        eng.dispose()
    if as_json:
        click.echo(json.dumps(q))
        return
    from rich.console import Console
    from rich.table import Table

    con = Console()
    con.print(f"{q['runs']} run(s), {q['decisions']} decisions: "
              + ", ".join(f"{k} {v}" for k, v in q["by_decision"].items()))

    def table(title, header, rows):
        t = Table(title=title)
        for h in header:
            t.add_column(h, justify="right")
        for r in rows:
            t.add_row(*["-" if v is None else (f"{v:.4f}" if isinstance(v, float) else str(v)) for v in r])
        con.print(t)

    table("by reason", ["decision", "reason", "n"], [[r["decision"], r["reason"], r["n"]] for r in q["by_reason"]])
    table("per hour (UTC)", ["hour", "decisions", "rejected", "reject rate"],
          [[r["hour"], r["decisions"], r["rejected"], r["reject_rate"]] for r in q["per_hour"]])
    table("per lot", ["lot", "runs", "decisions", "rejected", "reject rate"],
          [[r["lot"], r["runs"], r["decisions"], r["rejected"], r["reject_rate"]] for r in q["per_lot"]])
    table("per line", ["line", "line id", "runs", "decisions", "rejected", "reject rate"],
          [[r["line"], r["line_id"], r["runs"], r["decisions"], r["rejected"], r["reject_rate"]]
           for r in q["per_line"]])


@records.command("report")
@click.option("--db", required=True, metavar="URL", help="Results database (SQLite path or postgresql:// URL).")
@click.option("--lot", required=True, help="The lot to report.")
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Output folder (index.html and figures).")
@click.option("--worst", "n_worst", type=click.IntRange(min=0), default=8, show_default=True,
              help="Worst rejects to list and draw.")
@click.option("--force", is_flag=True, help="Replace an existing report in --out.")
def report(db: str, lot: str, out: str, n_worst: int, force: bool) -> None:
    """Shift / lot report page: runs, counts, reject rate over time, reasons, latency, worst rejects."""
    from foodvision.records.report import write_lot_report

    eng = _engine(db)
    try:
        page = write_lot_report(eng, lot, out, n_worst=n_worst, overwrite=force)
    except (LookupError, FileExistsError) as exc:
        raise click.UsageError(str(exc).strip("'\"")) from None
    finally:
        eng.dispose()
    click.echo(f"report: {page}")


@records.command("migrate")
@click.option("--db", required=True, metavar="URL", help="Results database (SQLite path or postgresql:// URL).")
@click.option("--to", "revision", default="head", show_default=True,
              help="Alembic revision: 0001 (schema v1), 0002 (v2) or head.")
def migrate(db: str, revision: str) -> None:
    """Create the results schema or upgrade it to the current version (rows are kept)."""
    from foodvision.records.database import create_engine, schema_revision, upgrade

    try:
        eng = create_engine(db)
    except (ValueError, FileNotFoundError) as exc:
        raise click.UsageError(f"--db: {exc}") from None
    try:
        before = schema_revision(eng)
        after = upgrade(eng, revision)
    finally:
        eng.dispose()
    click.echo(f"schema revision {before or 'none'} -> {after}")


@records.command("sync")
@click.argument("spool", type=click.Path(exists=True, dir_okay=False))
@click.option("--db", required=True, metavar="URL", help="Results database (SQLite path or postgresql:// URL).")
def sync(spool: str, db: str) -> None:
    """Write the records a run left in SPOOL (its database was down at the end) and remove SPOOL."""
    from foodvision.records.writer import sync_spool

    try:
        r = sync_spool(db, spool)
    except (ValueError, FileNotFoundError) as exc:
        raise click.UsageError(str(exc)) from None
    except Exception as exc:  # noqa: BLE001
        click.echo(f"database still unavailable ({type(exc).__name__}); {spool} kept", err=True)
        sys.exit(1)
    click.echo(f"{r['decision_rows']} decision rows ({r['operations']} operations) written; {spool} removed")
