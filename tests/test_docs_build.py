"""The documentation site builds with warnings as errors (``sphinx-build -W``), as CI needs.

Skipped where Sphinx, MyST or furo is not installed (the ``dev`` and ``docs`` extras have
them). The build imports every module of jaxvis for the API reference and calls every
subcommand's parser, so it also fails when a module stops importing or a docstring stops
parsing as reStructuredText.
"""

import subprocess
import sys
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"


@pytest.mark.slow
def test_sphinx_build_has_no_warnings(tmp_path):
    for module in ("sphinx", "myst_parser", "furo"):
        pytest.importorskip(module, reason=f"{module} is not installed (pip install -e '.[docs]')")
    command = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
               "-d", str(tmp_path / "doctrees"), str(DOCS), str(tmp_path / "html")]  # fmt: skip
    result = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, (result.stdout + result.stderr)[-6000:]
    for page in ("index", "cli", "config", "api/networks", "reproducing/fig4", "benchmarks"):
        assert (tmp_path / "html" / f"{page}.html").is_file(), page
