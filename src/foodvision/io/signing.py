"""Ed25519 signing keys of audit logs and model files.

The writer of an audit log (``walnut sort``, ``rig inspect``) and the trainer of a
model (``walnut train``) sign with a private key held on the writer's machine:

* the key file is ``--key PATH`` on the command line, else ``$FOODVISION_KEY``,
  else ``~/.config/foodvision/signing.key`` (:func:`default_key_path`);
* it is created on first use (PKCS#8 PEM, mode 0600, created with ``O_EXCL``
  so that two first runs cannot make two keys), and refused if group or others
  can read it;
* its public half is written beside every signed audit log (``LOG.pub``) and
  can be exported with :func:`write_public_key`.

A signature proves that the holder of the private key signed; it proves an
*origin* only if the verifier checks it against a public key kept apart from the
signed file (``foodvision audit verify LOG --public-key PUB``, ``--trusted-key``
for models).  A public key read from beside the log or from inside it only
proves that the file is consistent with itself.  See ``docs/reliability.md``.
"""

from __future__ import annotations

import hashlib
import os
import stat
from pathlib import Path

__all__ = ["default_key_path", "load_or_create_key", "resolve_key", "local_trusted_keys", "sign_digest",
           "check_digest_signature", "load_private_key", "read_public_keys", "public_key_hex",
           "public_key_from_hex", "fingerprint", "write_public_key", "sign", "verify_signature", "KeyFileError",
           "KEY_ENV"]

#: Environment variable naming the signing key file.
KEY_ENV = "FOODVISION_KEY"


class KeyFileError(ValueError):
    """A key file that cannot be used (unreadable, not an Ed25519 key, readable by others)."""


def default_key_path() -> Path:
    """The signing key file used when none is given: ``$FOODVISION_KEY``, else ``~/.config/foodvision/signing.key``."""
    env = os.environ.get(KEY_ENV)
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
    return Path(base) / "foodvision" / "signing.key"


def _serialization():
    from cryptography.hazmat.primitives import serialization

    return serialization


def load_private_key(path: str | os.PathLike):
    """Read an Ed25519 private key (PKCS#8 PEM) from ``path``.

    Raises
    ------
    KeyFileError
        The file is readable by group or others (``chmod 600 PATH``), or is not
        an unencrypted Ed25519 private key.
    FileNotFoundError
        No such file.
    """
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

    path = Path(path)
    st = path.stat()
    if os.name == "posix" and st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise KeyFileError(f"signing key '{path}' is accessible to group or others (mode "
                           f"{stat.S_IMODE(st.st_mode):04o}): run `chmod 600 {path}`")
    try:
        key = _serialization().load_pem_private_key(path.read_bytes(), password=None)
    except (ValueError, TypeError) as exc:
        raise KeyFileError(f"'{path}' is not an unencrypted PEM private key: {exc}") from None
    if not isinstance(key, Ed25519PrivateKey):
        raise KeyFileError(f"'{path}' holds a {type(key).__name__}, not an Ed25519 private key")
    return key


def load_or_create_key(path: str | os.PathLike | None = None):
    """The Ed25519 private key in ``path`` (default :func:`default_key_path`), created (0600) if missing.

    Returns
    -------
    (key, path, created) : (Ed25519PrivateKey, Path, bool)
    """
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

    path = Path(path) if path is not None else default_key_path()
    if path.exists():
        return load_private_key(path), path, False
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    key = Ed25519PrivateKey.generate()
    ser = _serialization()
    pem = key.private_bytes(ser.Encoding.PEM, ser.PrivateFormat.PKCS8, ser.NoEncryption())
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(str(tmp), os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(pem)
            fh.flush()
            os.fsync(fh.fileno())
        try:
            os.link(tmp, path)      # fails if another process created the key meanwhile: use that one
        except FileExistsError:
            return load_private_key(path), path, False
    finally:
        os.unlink(tmp)
    return key, path, True


def public_key_hex(key) -> str:
    """Raw public key (32 bytes) of a private or public Ed25519 key, as hex."""
    ser = _serialization()
    pub = key.public_key() if hasattr(key, "public_key") else key
    return pub.public_bytes(ser.Encoding.Raw, ser.PublicFormat.Raw).hex()


def public_key_from_hex(text: str):
    """An Ed25519 public key from its 64 hex digits."""
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

    try:
        raw = bytes.fromhex(text)
        return Ed25519PublicKey.from_public_bytes(raw)
    except (ValueError, TypeError) as exc:
        raise KeyFileError(f"not an Ed25519 public key (64 hex digits expected): {str(text)[:80]!r} ({exc})") from None


def fingerprint(public_hex: str) -> str:
    """Short name of a public key: the first 16 hex digits of the SHA-256 of its raw bytes."""
    return hashlib.sha256(bytes.fromhex(public_hex)).hexdigest()[:16]


def write_public_key(key, path: str | os.PathLike) -> Path:
    """Add the public half of ``key`` to the public key file ``path`` (one hex key a line; 0644)."""
    from foodvision.io.atomic import atomic_write_text

    path = Path(path)
    pub = public_key_hex(key)
    have = read_public_keys(path) if path.exists() else []
    if pub not in have:
        atomic_write_text(path, "".join(f"{k}\n" for k in [*have, pub]), overwrite=True)
    return path


def read_public_keys(path: str | os.PathLike) -> list[str]:
    """The public keys (hex) in a public key file: hex lines (``LOG.pub``), or a PEM public or private key.

    Raises
    ------
    KeyFileError
        The file holds neither.
    """
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

    path = Path(path)
    data = path.read_bytes()
    if b"-----BEGIN" in data:
        ser = _serialization()
        try:
            key = (ser.load_pem_private_key(data, password=None) if b"PRIVATE KEY" in data
                   else ser.load_pem_public_key(data))
        except (ValueError, TypeError) as exc:
            raise KeyFileError(f"'{path}': unreadable PEM key ({exc})") from None
        if not isinstance(key, (Ed25519PrivateKey, Ed25519PublicKey)):
            raise KeyFileError(f"'{path}' holds a {type(key).__name__}, not an Ed25519 key")
        return [public_key_hex(key)]
    keys = []
    for n, line in enumerate(data.decode("utf-8", "replace").splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        try:
            public_key_from_hex(line)
        except KeyFileError:
            raise KeyFileError(f"'{path}' line {n}: not an Ed25519 public key (64 hex digits expected)") from None
        keys.append(line.lower())
    if not keys:
        raise KeyFileError(f"'{path}' holds no public key")
    return keys


def sign(key, message: bytes) -> str:
    """Ed25519 signature of ``message`` as hex."""
    return key.sign(message).hex()


def verify_signature(public_hex: str, signature_hex: str, message: bytes) -> bool:
    """True if ``signature_hex`` is the signature of ``message`` by the key ``public_hex``."""
    from cryptography.exceptions import InvalidSignature

    try:
        public_key_from_hex(public_hex).verify(bytes.fromhex(signature_hex), message)
    except (InvalidSignature, ValueError, TypeError, KeyFileError):
        return False
    return True


def resolve_key(key):
    """(private key or None, key file or None) from a ``key`` argument.

    ``"default"``: the key file of :func:`default_key_path`, created on first use; a path: that key file,
    created on first use; a key object: itself; None: no signing.
    """
    import logging

    if key is None:
        return None, None
    if isinstance(key, (str, os.PathLike)):
        k, path, created = load_or_create_key(None if isinstance(key, str) and key == "default" else key)
        if created:
            logging.getLogger(__name__).warning("created the signing key %s (mode 0600); keep a copy of its "
                                                "public half elsewhere to verify what it signs", path)
        return k, path
    if hasattr(key, "sign") and hasattr(key, "public_key"):
        return key, None
    raise TypeError(f"key must be 'default', a key file path, an Ed25519PrivateKey or None, got {type(key).__name__}")


def local_trusted_keys(files=(), key=None) -> list[str]:
    """Public keys (hex) a verifier on this machine trusts: those in ``files``, and the public half of the
    local signing key (``key`` or :func:`default_key_path`) if that file exists (it is not created)."""
    out = [k for f in files for k in read_public_keys(f)]
    path = Path(key) if key is not None else default_key_path()
    if path.is_file():
        out.append(public_key_hex(load_private_key(path)))
    return out


def sign_digest(key, domain: str, digest: str) -> str:
    """Signature (hex) of a content digest under a domain label (``"foodvision-model-v1"``)."""
    return sign(key, f"{domain}\n{digest}".encode())


def check_digest_signature(public_hex: str, signature_hex: str, domain: str, digest: str) -> bool:
    """True if :func:`sign_digest` of ``digest`` under ``domain`` by ``public_hex`` gives ``signature_hex``."""
    return verify_signature(public_hex, signature_hex, f"{domain}\n{digest}".encode())
