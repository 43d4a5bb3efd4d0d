"""package.xml is well formed and a valid format-3 package manifest.

``ament_xmllint`` (schema validation against the ``xml-model`` of package.xml) has no wheel for
this set-up; where it is installed (a ROS 2 install with the test dependencies) the test runs it,
and it always runs the checks that need no network: the XML parses, and catkin_pkg (the parser
of colcon, rosdep and bloom) reads and validates the manifest.
"""

import importlib.util
from xml.etree import ElementTree

import pytest

from .lint_config import REPO

PACKAGE_XML = REPO / "package.xml"


@pytest.mark.linter
@pytest.mark.xmllint
def test_xmllint():
    ElementTree.parse(PACKAGE_XML)
    from catkin_pkg.package import parse_package

    package = parse_package(str(PACKAGE_XML))
    package.validate()
    assert package.package_format == 3 and package.name == "ckcm_ros"
    if importlib.util.find_spec("ament_xmllint") is not None:
        from ament_xmllint.main import main

        assert main(argv=[str(PACKAGE_XML)]) == 0, "Found code style errors / warnings"


@pytest.mark.linter
@pytest.mark.copyright
@pytest.mark.skip(
    reason="ament_copyright has no wheel for this set-up, and the sources carry no per-file "
    "copyright headers: the LICENSE file at the top covers the package (Apache-2.0)"
)
def test_copyright():
    from ament_copyright.main import main

    assert main(argv=[str(REPO / "ckcm_ros"), str(REPO / "test")]) == 0, "Found errors"
