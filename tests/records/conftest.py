"""Fixtures of the results-database tests: a throw-away PostgreSQL cluster, SQLite files, a sorter model.

The PostgreSQL server is real: a cluster created with ``initdb`` in a temporary folder,
started with ``pg_ctl`` on 127.0.0.1 (a free port) and a unix socket in that folder, run as
the ``postgres`` system user when the tests run as root (the server refuses root), and
stopped and removed at the end of the session.  Without the binaries the PostgreSQL tests
are skipped, except in CI (``CI`` set), where that is a failure: CI installs them.
"""

from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import tempfile
import uuid
from pathlib import Path

import pytest
from fillet_pass import record_fillet_pass


def _pg_bin() -> Path | None:
    found = shutil.which("initdb")
    if found and shutil.which("pg_ctl"):
        return Path(found).resolve().parent
    cands = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"),
                   key=lambda p: int(Path(p).parts[-3]) if Path(p).parts[-3].isdigit() else 0)
    return Path(cands[-1]).parent if cands else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class PgServer:
    """A PostgreSQL cluster in a temporary folder; :meth:`stop` and :meth:`start` it at will."""

    def __init__(self, bindir: Path) -> None:
        self.bindir = bindir
        self.root = Path(tempfile.mkdtemp(prefix="fvpg-"))
        self.data = self.root / "data"
        self.port = _free_port()
        self.user = "fv"
        self._as: list[str] = []
        if os.geteuid() == 0:
            import pwd

            try:
                pwd.getpwnam("postgres")
            except KeyError:
                subprocess.run(["useradd", "--system", "--no-create-home", "postgres"], check=True, timeout=30)
            self._as = ["runuser", "-u", "postgres", "--"]
            shutil.chown(self.root, "postgres")
            os.chmod(self.root, 0o700)
        self._run("initdb", "-D", str(self.data), "-A", "trust", "-U", self.user, "-E", "UTF8", "--no-sync")
        self.start()

    def _run(self, tool: str, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
        return subprocess.run([*self._as, str(self.bindir / tool), *args], check=True, timeout=timeout,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

    def start(self) -> None:
        opts = (f"-c listen_addresses=127.0.0.1 -p {self.port} -k {self.root} -c fsync=off "
                "-c synchronous_commit=off -c full_page_writes=off")
        self._run("pg_ctl", "-D", str(self.data), "-l", str(self.root / "server.log"), "-o", opts, "-w", "-t", "60",
                  "start")

    def stop(self, mode: str = "fast") -> None:
        self._run("pg_ctl", "-D", str(self.data), "-m", mode, "-w", "-t", "60", "stop")

    def url(self, dbname: str = "postgres") -> str:
        return f"postgresql://{self.user}@127.0.0.1:{self.port}/{dbname}"

    def create_database(self) -> str:
        import psycopg

        name = "t_" + uuid.uuid4().hex[:12]
        with psycopg.connect(f"host=127.0.0.1 port={self.port} user={self.user} dbname=postgres",
                             autocommit=True, connect_timeout=10) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def close(self) -> None:
        try:
            self.stop("immediate")
        except subprocess.CalledProcessError:
            pass                      # already stopped
        finally:
            shutil.rmtree(self.root, ignore_errors=True)


@pytest.fixture(scope="session")
def pg_server():
    bindir = _pg_bin()
    if bindir is None:
        msg = "PostgreSQL server binaries (initdb, pg_ctl) not found: apt-get install -y postgresql"
        if os.environ.get("CI"):
            pytest.fail(msg + " (CI must have them: .ci/run installs them)")
        pytest.skip(msg)
    srv = PgServer(bindir)
    try:
        yield srv
    finally:
        srv.close()


@pytest.fixture
def pg_url(pg_server):
    """A fresh, empty PostgreSQL database on the session's server."""
    return pg_server.create_database()


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request, tmp_path):
    """Each test with this fixture runs once against SQLite and once against PostgreSQL."""
    if request.param == "sqlite":
        return str(tmp_path / "results.sqlite")
    return request.getfixturevalue("pg_url")


@pytest.fixture(scope="session")
def model(request, tmp_path_factory):
    """A small sorter model (the tests check the machinery, not the accuracy), cached between test runs
    in pytest's cache folder (in the session's temporary folder when the cache plugin is off)."""
    from foodvision.sorter.training import default_model

    cache = getattr(request.config, "cache", None)
    folder = Path(cache.mkdir("foodvision-records-model")) if cache is not None else tmp_path_factory.mktemp("cache")
    model, _ = default_model(seed=0, n_fragments=120, cache=folder)
    return model


@pytest.fixture(scope="session")
def model_path(model, tmp_path_factory):
    p = tmp_path_factory.mktemp("model") / "m.skops"
    model.save(p)
    return p


@pytest.fixture(scope="session")
def recording(tmp_path_factory):
    """Two fillets of the default rig, contaminated: at least one reject, with crops."""
    return record_fillet_pass(tmp_path_factory.mktemp("poultry"), 2, contaminated_fraction=1.0)
