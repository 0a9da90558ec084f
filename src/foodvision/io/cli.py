"""``foodvision audit``: verify signed, hash-chained audit logs."""

from __future__ import annotations

import json
import sys

import click

from foodvision.io.audit import verify_audit_log


@click.group()
def audit() -> None:
    """Signed, hash-chained audit logs (reject decisions of the poultry line and the walnut sorter)."""


@audit.command("verify")
@click.argument("log", type=click.Path(exists=True, dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print the result as one JSON object.")
@click.option("--db", default=None, metavar="URL",
              help="Also check that this results database holds exactly the log's decisions.")
@click.option("--public-key", "public_keys", multiple=True, type=click.Path(exists=True, dir_okay=False),
              help="Trusted public key file (LOG.pub of the writer, kept apart from the log, or the writer's "
                   "key file); repeatable. Without it the key beside the log (LOG.pub) is used, which only "
                   "proves that the log is consistent with itself.")
@click.option("--live", is_flag=True, help="The log is still being written: a last run without its run end "
                                            "is not an error.")
@click.option("--allow-unsigned", is_flag=True, help="Accept a log of the unsigned format (chain checked only).")
def verify(log: str, as_json: bool, db: str | None = None, public_keys: tuple[str, ...] = (), live: bool = False,
           allow_unsigned: bool = False) -> None:
    """Check the chain, the signatures and the run markers of LOG; exit 1 at the first bad line.

    Fails on a record altered, removed, inserted or re-chained, a missing run end (a cut log, a killed
    run; --live for a running one), an empty file, an unsigned log (unless --allow-unsigned), a run
    signed by a key other than --public-key.
    """
    from foodvision.io.signing import KeyFileError, read_public_keys

    keys: list[str] | None = None
    if public_keys:
        try:
            keys = [k for p in public_keys for k in read_public_keys(p)]
        except KeyFileError as exc:
            raise click.BadParameter(str(exc), param_hint="--public-key") from None
    try:
        res = verify_audit_log(log, public_keys=keys, live=live, allow_unsigned=allow_unsigned)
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
        if not res.signed:
            how = "UNSIGNED (format before signing: chain intact, not tamper-evident)"
        elif res.key_source == "given":
            how = f"signed by {', '.join(res.signers)} (trusted key given)"
        else:
            how = (f"signed by {', '.join(res.signers)} (key {'beside' if res.key_source == 'beside' else 'inside'} "
                   "the log: proves consistency only; pass --public-key to check who signed)")
        click.echo(f"OK: {res.n_records} records in {res.runs} run(s), {how}, chain head {res.head[:16]}...")
        for w in res.warnings:
            click.echo(f"note: {w}")
    else:
        click.echo(f"BROKEN at line {res.first_bad_line}: {res.reason} ({res.n_records} records verified before it)")
    if rec is not None and not as_json:
        click.echo(rec.message())
    sys.exit(0 if res.ok and (rec is None or rec.ok) else 1)


def key_option(f):
    """``--key FILE``: the Ed25519 signing key of what the command writes."""
    return click.option("--key", "key_path", type=click.Path(dir_okay=False), default=None,
                        help="Signing key file (default: $FOODVISION_KEY, else ~/.config/foodvision/signing.key; "
                             "created with mode 0600 on first use).")(f)


def trust_options(f):
    """``--allow-unsigned`` and ``--trusted-key FILE`` of a command that loads a signed model."""
    f = click.option("--trusted-key", "trusted_keys", multiple=True, type=click.Path(exists=True, dir_okay=False),
                     help="Public key file of a model signer to trust (repeatable; the local signing key is "
                          "always trusted).")(f)
    return click.option("--allow-unsigned", is_flag=True,
                        help="Use a model that is unsigned, wrongly signed or signed by an untrusted key "
                             "(its hash is still checked; the summary records what was found).")(f)


def trusted_key_list(files: tuple[str, ...] = (), key_path: str | None = None) -> list[str]:
    """The public keys (hex) trusted by a command: ``--trusted-key`` files and the local key (click errors)."""
    from foodvision.io.signing import KeyFileError, local_trusted_keys

    try:
        return local_trusted_keys(files, key_path)
    except (KeyFileError, OSError) as exc:
        raise click.BadParameter(str(exc), param_hint="--trusted-key / --key") from None
