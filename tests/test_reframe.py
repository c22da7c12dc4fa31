"""Re-framing on canvas changes (viewer.tab.framing.CameraFraming), through a raw client.

Oracle: what the browser reports. viser's adaptive pixel ratio shrinks a slow renderer's
drawing buffer (e.g. 956 x 720 to 836 x 630 px), moving the reported aspect by well under
1 %: the views must not be framed again (that would undo the user's camera moves). A resized
window (20 % here) must frame them again for the new aspect.
"""

from __future__ import annotations

import asyncio
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from attitude_lab.viewer.tab.framing import REFRAME_ASPECT_RTOL  # noqa: E402
from raw_viser_client import RawClient  # noqa: E402


def _camera(width: int, height: int) -> dict:
    return {
        "type": "ViewerCameraMessage",
        "wxyz": [1.0, 0.0, 0.0, 0.0],
        "position": [3.0, 3.0, 3.0],
        "fov": 1.0,
        "near": 0.01,
        "far": 1000.0,
        "image_height": height,
        "image_width": width,
        "look_at": [0.0, 0.0, 0.0],
        "up_direction": [0.0, 0.0, 1.0],
    }


def test_invariant_pixel_ratio_flips_do_not_reframe_a_resize_does(viewer):
    async def go() -> tuple:
        client = await RawClient(viewer.url).connect()
        try:
            await client.wait_ready(timeout=60)
            session = next(iter(viewer.sessions.values()))
            for _ in range(100):
                framed = session.framing.framed
                if framed is not None and framed[2] == round(1280 / 720, 3):
                    break
                await asyncio.sleep(0.05)
            framed = session.framing.framed
            # 1280 x 720 at a pixel ratio of 0.875: 1120 x 630 is the same aspect; 1119 x 630
            # (rounding of the buffer) differs by 0.09 %.
            await client.send(_camera(1119, 630))
            await asyncio.sleep(0.5)
            after_flip = session.framing.framed
            await client.send(_camera(1280, 900))
            for _ in range(100):
                if session.framing.framed != framed:
                    break
                await asyncio.sleep(0.05)
            return framed, after_flip, session.framing.framed
        finally:
            await client.close()

    framed, after_flip, after_resize = asyncio.run(go())
    assert abs(1119 / 630 / (1280 / 720) - 1.0) < REFRAME_ASPECT_RTOL
    assert framed is not None and framed[2] == round(1280 / 720, 3)
    assert after_flip == framed  # not framed again
    assert after_resize is not None and after_resize[2] == round(1280 / 900, 3)
