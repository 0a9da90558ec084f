"""Files foodvision reads and writes: atomic writes, audit logs, recordings,
model and calibration files."""

from foodvision.io.atomic import atomic_write, atomic_write_bytes, atomic_write_json, atomic_write_text
from foodvision.io.audit import AuditLog, AuditVerification, verify_audit_log

__all__ = [
    "atomic_write",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "AuditLog",
    "AuditVerification",
    "verify_audit_log",
]
