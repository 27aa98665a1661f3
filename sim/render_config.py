"""Frozen configuration of the offscreen video: frame size, frame rate, layout, camera, overlays, HUD."""

from __future__ import annotations

from dataclasses import dataclass, field

from sim.config import _check

__all__ = ["RENDER_CAMERAS", "RENDER_LAYOUTS", "RenderConfig", "X264_PRESETS"]


RENDER_CAMERAS = ("high_chase", "follow", "top", "chase")
RENDER_LAYOUTS = ("composite", "3d", "map")
X264_PRESETS = ("ultrafast", "superfast", "veryfast", "faster", "fast", "medium", "slow")


@dataclass(frozen=True)
class RenderConfig:
    """Offscreen video: frame size, frame rate, layout, camera, overlays, HUD.

    ``width`` × ``height`` is the size of the video frame.  ``layout``: ``composite`` (the 3-D view
    on the left, a top-down map on the right), ``3d`` or ``map`` alone.  ``camera``:
    ``high_chase`` (a free camera ``chase_distance_m`` behind the robot's direction of travel,
    looking ``chase_pitch_deg`` below the horizon, heading smoothed over
    ``chase_smoothing_s``, pedestrians between it and the robot drawn with ``occluder_alpha``),
    or the model's ``follow`` / ``top`` / ``chase`` cameras.  The map shows ``map_span_m`` around
    the robot and the last ``trail_s`` of its path.  ``antialias_samples`` (MSAA) multiplies
    llvmpipe's cost (4 samples ≈ 2.6× a frame), so it is off by default.
    ``floor_texture`` draws the model's checker floor (≈1.5× a frame on llvmpipe) instead of a
    plain floor with a 1 m grid.  ``quality_crf`` and ``encoder_preset`` are x264's quality and
    speed/size trade-off (``ultrafast``: ≈0.45× the CPU of ``veryfast`` for ≈3× the size; the
    encoder is a third of the CPU of a composite frame otherwise).  Frames are sampled every 1/``fps`` s of
    simulated time, so the video lasts as long as the simulated run at any ``fps``.  Shadows are
    slow on llvmpipe (≈3× the cost of a frame).
    """

    width: int = field(
        default=1280, metadata={"doc": "video frame width (pixels)", "range": "[16, 4096]"}
    )
    height: int = field(
        default=720, metadata={"doc": "video frame height (pixels)", "range": "[16, 4096]"}
    )
    fps: int = field(
        default=10,
        metadata={
            "doc": "video frames per second of simulated time (the video lasts as long as the run)",
            "range": "[1, 120]",
        },
    )
    camera: str = field(
        default="high_chase",
        metadata={
            "doc": "3-D view: high_chase (free camera behind the direction of travel) or the model's follow, top, chase cameras",
            "choices": RENDER_CAMERAS,
        },
    )
    shadows: bool = field(
        default=False, metadata={"doc": "draw shadows (about 3× the cost of a frame on llvmpipe)"}
    )
    overlays: bool = field(
        default=True,
        metadata={
            "doc": "draw the scan points, the obstacle circles and the planned path over the 3-D view"
        },
    )
    layout: str = field(
        default="composite",
        metadata={
            "doc": "frame layout: composite (3-D view left, top-down map right), 3d or map alone",
            "choices": RENDER_LAYOUTS,
        },
    )
    hud: bool = field(
        default=True,
        metadata={
            "doc": "draw the text panel: time, v and ω, command and perception status, following error, clearance"
        },
    )
    map_span_m: float = field(
        default=11.0,
        metadata={
            "used_when": ("layout", ("composite", "map")),
            "doc": "side of the square the top-down map shows around the robot (m)",
            "range": "[1, 200]",
        },
    )
    trail_s: float = field(
        default=30.0,
        metadata={
            "used_when": ("layout", ("composite", "map")),
            "doc": "the map draws the robot's path over this last stretch of time (s)",
            "range": "[0, 3600]",
        },
    )
    chase_distance_m: float = field(
        default=9.0,
        metadata={
            "used_when": ("camera", ("high_chase",)),
            "doc": "camera distance behind the robot (m)",
            "range": "[0.5, 50]",
        },
    )
    chase_pitch_deg: float = field(
        default=62.0,
        metadata={
            "used_when": ("camera", ("high_chase",)),
            "doc": "camera pitch below the horizon (degrees)",
            "range": "[0, 90]",
        },
    )
    chase_smoothing_s: float = field(
        default=1.5,
        metadata={
            "used_when": ("camera", ("high_chase",)),
            "doc": "time constant smoothing the camera heading (s; 0: none)",
            "range": "[0, 10]",
        },
    )
    occluder_alpha: float = field(
        default=0.25,
        metadata={
            "used_when": ("camera", ("high_chase",)),
            "doc": "opacity of pedestrians between the camera and the robot (0 transparent, 1 opaque)",
            "range": "[0, 1]",
        },
    )
    quality_crf: int = field(
        default=25,
        metadata={
            "doc": "x264 constant rate factor: 0 lossless, 51 worst; lower is larger files",
            "range": "[0, 51]",
        },
    )
    encoder_preset: str = field(
        default="ultrafast",
        metadata={
            "doc": "x264 preset: speed against file size (ultrafast ≈0.45× the CPU of veryfast for ≈3× the size)",
            "choices": X264_PRESETS,
        },
    )
    antialias_samples: int = field(
        default=0,
        metadata={
            "doc": "MSAA samples per pixel (0: off; 4 ≈ 2.6× the cost of a frame on llvmpipe)",
            "choices": (0, 2, 4, 8),
        },
    )
    floor_texture: bool = field(
        default=False,
        metadata={
            "doc": "draw the model's checker floor (≈1.5× a frame) instead of a plain floor with a 1 m grid"
        },
    )

    def __post_init__(self) -> None:
        _check(16 <= self.width <= 4096, "render.width", "in [16, 4096]")
        _check(16 <= self.height <= 4096, "render.height", "in [16, 4096]")
        # H.264 (yuv420p) needs even sizes; the offscreen buffer is sized from these.
        _check(self.width % 2 == 0, "render.width", "an even number of pixels")
        _check(self.height % 2 == 0, "render.height", "an even number of pixels")
        _check(1 <= self.fps <= 120, "render.fps", "in [1, 120]")
        _check(
            self.camera in RENDER_CAMERAS,
            "render.camera",
            "one of " + ", ".join(f"'{c}'" for c in RENDER_CAMERAS),
        )
        _check(
            self.layout in RENDER_LAYOUTS,
            "render.layout",
            "one of " + ", ".join(f"'{c}'" for c in RENDER_LAYOUTS),
        )
        if self.layout == "composite":
            _check(self.width >= 64, "render.width", ">= 64 for the composite layout")
        _check(1.0 <= self.map_span_m <= 200.0, "render.map_span_m", "in [1, 200] m")
        _check(0.0 <= self.trail_s <= 3600.0, "render.trail_s", "in [0, 3600] s")
        _check(0.5 <= self.chase_distance_m <= 50.0, "render.chase_distance_m", "in [0.5, 50] m")
        _check(
            0.0 <= self.chase_pitch_deg <= 90.0,
            "render.chase_pitch_deg",
            "in [0, 90] degrees below the horizon",
        )
        _check(0.0 <= self.chase_smoothing_s <= 10.0, "render.chase_smoothing_s", "in [0, 10] s")
        _check(0.0 <= self.occluder_alpha <= 1.0, "render.occluder_alpha", "in [0, 1]")
        _check(0 <= self.quality_crf <= 51, "render.quality_crf", "in [0, 51] (H.264 CRF)")
        _check(
            self.encoder_preset in X264_PRESETS,
            "render.encoder_preset",
            "one of " + ", ".join(X264_PRESETS),
        )
        _check(self.antialias_samples in (0, 2, 4, 8), "render.antialias_samples", "0, 2, 4 or 8")
