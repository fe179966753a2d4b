"""docs/conventions.md states the class, camera and registry lists the code uses."""
import re
from pathlib import Path

from dort_plugin import registry
from dort_plugin.datasets.classes import ATTRIBUTES, CAMERAS, CLASSES, TRACKING_CLASSES

DOC = (Path(__file__).resolve().parents[1] / "docs" / "conventions.md").read_text()


def listed_after(marker: str) -> list:
    """The comma-separated names following ``marker`` up to the next full stop or bracket."""
    text = " ".join(DOC[DOC.index(marker) + len(marker):].split())
    return [n.strip(" `") for n in re.split(r"[.()]", text, maxsplit=1)[0].split(",")]


def test_class_camera_and_tracking_lists_match_the_code():
    assert listed_after("in this order (`CLASSES`):") == list(CLASSES)
    assert listed_after("in the order `CAMERAS`:") == list(CAMERAS)
    assert listed_after("sorted by\n  name:") == list(TRACKING_CLASSES)
    assert f"the {len(ATTRIBUTES)} nuScenes attributes" in DOC


def test_every_registry_is_named():
    for name in registry.__all__:
        assert f"`{name}`" in DOC, name
