"""The records writer in a child process (what ``walnut sort --db`` runs): the rows equal the audit log; a writer
process that dies is reported, the line goes on and what reached the spool stays there."""

import os
import signal

from procs import children, running, wait_gone
from test_records_runs import _assert_rows_equal_log, _db_rows

from foodvision.io.audit import AuditLog, verify_audit_log
from foodvision.io.observers import LineObserver
from foodvision.records.process import RecordsProcess


def _sort(model, url, tmp_path, seconds=1.0, extra=(), **kw):
    from foodvision.sorter.simulate import simulate_sort

    ap = tmp_path / "audit.jsonl"
    with AuditLog(ap, fsync=False) as audit:
        obs = RecordsProcess(url, tmp_path / "records-spool.jsonl", line_id="W1", lot_id="LOT-7", audit_log=str(ap),
                             output_dir=str(tmp_path), preload=("foodvision.sorter.decision",), **kw)
        obs.audit = audit
        assert running(obs.pid) and obs.pid != os.getpid()
        summary = simulate_sort(seconds, 0, model, audit=audit, observers=[obs, *[e(obs) for e in extra]])
    return summary, obs.close(), ap, obs


def test_a_sort_through_the_writer_process_is_recorded_exactly(model, db_url, tmp_path):
    summary, st, ap, obs = _sort(model, db_url, tmp_path)
    assert st["written"] == st["decisions"] == summary["fragments"] > 0 and st["spooled"] == st["pending"] == 0
    assert obs.exitcode == 0 and obs.lost == 0 and not children()
    rows, run = _db_rows(db_url, st["run_id"])
    _assert_rows_equal_log(rows, ap, "walnut")
    assert run["audit_head"] == verify_audit_log(ap).data_head and run["lot_id"] == "LOT-7"  # before the run end
    assert run["summary"]["fragments"] == summary["fragments"]


class _Kill(LineObserver):
    """Kills the writer process after a few blocks (on the line thread: it only simulates a crash)."""

    def __init__(self, target):
        self.target, self.blocks = target, 0

    def status(self, state):
        self.blocks += 1
        if self.blocks == 5:
            os.kill(self.target.pid, signal.SIGKILL)
            assert wait_gone(self.target.pid, 10)


def test_a_writer_process_that_dies_is_reported_and_the_line_goes_on(model, tmp_path, caplog):
    summary, st, ap, obs = _sort(model, str(tmp_path / "results.sqlite"), tmp_path, extra=[_Kill])
    assert summary["fragments"] > 0 and summary["decisions_logged"] == summary["fragments"]
    assert obs.exitcode == -signal.SIGKILL and obs.lost > 0 and not children()
    assert st["written"] is None and st["decisions"] == summary["fragments"]
    assert "ended with code -9" in st["last_error"]
    assert any("foodvision-records process died" in r.getMessage() for r in caplog.records)
