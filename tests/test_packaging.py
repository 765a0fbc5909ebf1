"""The package metadata installs without deprecation warnings: the
license is an SPDX expression (a ``LicenseRef-`` for a proprietary one), not the TOML table
setuptools deprecates, and the build requires a setuptools that reads that form (77+)."""

import re
import tomllib

from support import ROOT


def test_license_is_an_spdx_string_and_setuptools_reads_it():
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    license_ = pyproject["project"]["license"]
    assert isinstance(license_, str) and re.fullmatch(r"LicenseRef-[A-Za-z0-9.-]+", license_), license_
    assert not any(c.startswith("License ::") for c in pyproject["project"].get("classifiers", []))
    (setuptools,) = [r for r in pyproject["build-system"]["requires"] if r.startswith("setuptools")]
    minimum = re.fullmatch(r"setuptools>=(\d+)(\.\d+)*", setuptools)
    assert minimum and int(minimum.group(1)) >= 77, setuptools
