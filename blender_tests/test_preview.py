"""Preview strip: the fixture motion rendered with Cycles into one PNG with a visible, lit character."""
import os
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bpy  # noqa: E402
import numpy as np  # noqa: E402
from harness import FIXTURE, SOURCE_DIR, Suite, blender_command  # noqa: E402

SCRIPT = os.path.join(SOURCE_DIR, "addon", "moddm", "render_preview.py")


def test_fixture_strip():
    out = os.path.join(os.environ.get("MODDM_PREVIEW_DIR") or tempfile.mkdtemp(prefix="moddm_preview_"), "strip.png")
    command = blender_command("--motion", FIXTURE, "--out", out, "--frames", "4", "--size", "128", "--samples", "8",
                              script=SCRIPT)
    result = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    image = bpy.data.images.load(out)
    width, height = image.size
    assert (width, height) == (4 * 128 + 3 * 4, 128), image.size
    pixels = np.empty(width * height * 4, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    rgb = pixels.reshape(height, width, 4)[..., :3]
    # The mannequin is orange (red well above blue) and takes a fair share of every tile.
    for i in range(4):
        tile = rgb[:, i * 132:i * 132 + 128]
        character = (tile[..., 0] > tile[..., 2] + 0.15).mean()
        assert 0.02 < character < 0.5, (i, character)
        assert tile.mean() > 0.1, "lit"
    print(f"  strip {width}x{height} at {out}")


suite = Suite("test_preview")
suite.run(test_fixture_strip)
suite.finish()
