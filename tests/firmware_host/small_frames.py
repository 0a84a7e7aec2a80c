"""Smaller simulated frames for the tests that are not about frames.

A quarter of the pixels of configs/sim.toml's 1280 x 1024, at the same 10 px/mm with the dish
centre at the image centre: the swimmer is seen anywhere within 25 mm of the centre (paths O
and N stay within 20 mm), and a tick is simulated and rendered in ~0.5 ms instead of ~1.05 ms.
"""

SMALL_FRAMES = [
    "sim.camera.width_px=640",
    "sim.camera.height_px=512",
    "camera_map.u0_px=320",
    "camera_map.v0_px=256",
]
