"""``foodvision audit``: verify hash-chained audit logs."""

from __future__ import annotations

import json
import sys

import click

from foodvision.io.audit import verify_audit_log


@click.group()
def audit() -> None:
    """Hash-chained audit logs (reject decisions of the poultry line and the walnut sorter)."""


@audit.command("verify")
@click.argument("log", type=click.Path(exists=True, dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print the result as one JSON object.")
@click.option("--db", default=None, metavar="URL",
              help="Also check that this results database holds exactly the log's decisions.")
def verify(log: str, as_json: bool, db: str | None = None) -> None:
    """Check the hash chain of LOG; exit 1 if any line was altered, removed or inserted."""
    try:
        res = verify_audit_log(log)
    except UnicodeDecodeError as exc:  # a binary or foreign file: not an audit log at all
        msg = (f"'{log}' is not an audit log: byte {exc.start} is not UTF-8 text ({exc.reason}); an audit log is "
               "JSON lines written by foodvision")
        click.echo(json.dumps({"ok": False, "n_records": 0, "first_bad_line": None, "reason": msg}) if as_json
                   else f"BROKEN: {msg}")
        sys.exit(1)
    rec = None
    if db is not None:
        from foodvision.records.verify import verify_records

        rec = verify_records(log, db)
    if as_json:
        click.echo(json.dumps({**res.to_dict(), **({"records": rec.to_dict()} if rec is not None else {})}))
    elif res.ok:
        click.echo(f"OK: {res.n_records} records, chain head {res.head[:16]}...")
    else:
        click.echo(f"BROKEN at line {res.first_bad_line}: {res.reason} ({res.n_records} records verified before it)")
    if rec is not None and not as_json:
        click.echo(rec.message())
    sys.exit(0 if res.ok and (rec is None or rec.ok) else 1)
