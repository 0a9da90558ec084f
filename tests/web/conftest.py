"""Fixtures of the live-page tests: a small sorter model, a small contaminated fillet pass, a real browser."""

import shutil
from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import threadpool_limits


@pytest.fixture(scope="session")
def model():
    from foodvision.sorter.training import train_default_model

    # the sorter tests' small model: the tests check the machinery, not the accuracy
    return train_default_model(n_fragments=120, seed=0)


@pytest.fixture(scope="session")
def fillet_recording(tmp_path_factory):
    """A recorded fillet pass of three fillets, two of them contaminated, and its rig file (truth.json)."""
    from foodvision.io.recording import RecordingWriter
    from foodvision.sim.poultry import simulate_fillets
    from foodvision.sim.rig import default_rig
    from foodvision.sim.twin import RigTwin

    rig = default_rig()
    twin = RigTwin(rig, seed=3)
    rec = tmp_path_factory.mktemp("poultry") / "REC"
    w = RecordingWriter(rec, rig.public(), None)
    with threadpool_limits(1):
        simulate_fillets(w, twin, 3, np.random.default_rng(5), layout_kwargs={"contaminated_fraction": 0.67})
    w.write_json("truth.json", twin.truth())
    w.close()
    return rec, rec / "truth.json"


@pytest.fixture
def browser(tmp_path):
    """Debian's chromium, headless, driven by Selenium through /usr/bin/chromedriver (a fresh profile)."""
    driver_path = shutil.which("chromedriver") or "/usr/bin/chromedriver"
    if not Path(driver_path).exists():
        pytest.fail("the browser tests need Debian's chromium and chromium-driver: "
                    "apt-get install -y chromium chromium-driver")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    for a in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
              "--disable-background-networking", "--disable-component-update", "--disable-sync",
              "--disable-dev-shm-usage", "--window-size=1400,1500", f"--user-data-dir={tmp_path / 'profile'}"):
        opts.add_argument(a)
    if Path("/usr/bin/chromium").exists():
        opts.binary_location = "/usr/bin/chromium"
    drv = webdriver.Chrome(service=Service(driver_path), options=opts)
    drv.set_page_load_timeout(60)
    drv.set_script_timeout(30)
    try:
        yield drv
    finally:
        drv.quit()


@pytest.fixture(scope="session")
def model_path(model, tmp_path_factory):
    p = tmp_path_factory.mktemp("model") / "m.skops"
    model.save(p)
    return p
