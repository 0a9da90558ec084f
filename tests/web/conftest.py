"""Fixtures of the live-page tests: a small sorter model, a small contaminated fillet pass, a real browser."""

import shutil
from pathlib import Path

import pytest
from fillet_pass import record_fillet_pass


@pytest.fixture(scope="session")
def model():
    from foodvision.sorter.training import train_default_model

    # the sorter tests' small model: the tests check the machinery, not the accuracy
    return train_default_model(n_fragments=120, seed=0)


@pytest.fixture(scope="session")
def fillet_recording(tmp_path_factory):
    """A recorded fillet pass of three fillets, two of them contaminated, and its rig file (truth.json)."""
    rec = record_fillet_pass(tmp_path_factory.mktemp("poultry"), 3, contaminated_fraction=0.67)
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
