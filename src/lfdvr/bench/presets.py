"""What a benchmark run measures: studies (grids of configurations) grouped in presets.

The paper's protocol: the rig makes a full rotation about the volume in 50
steps; brick sizes 16^3..512^3; 1 to 32^2 views; 1K^2, 2K^2 and 4K^2 total
resolution; shading off and on; naive, octree and bricked timed in the same
run. A `Study` is one such grid; `steps` of the 50 orbit positions are
sampled evenly (all 50 in the paper preset).
"""

from __future__ import annotations

import dataclasses

#: Renderer names -> lfdvr.render keywords. "bricked" is lfdvr's brick
#: renderer (empty leaves skipped inside bricks); "bricked-paper" samples
#: every cell of a non-empty brick, as the paper does.
RENDERERS = {
    "naive": dict(method="naive"),
    "octree": dict(method="octree"),
    "bricked": dict(method="bricked", leaf_skip=True),
    "bricked-paper": dict(method="bricked", leaf_skip=False),
}
BRICKED = ("bricked", "bricked-paper")
ORBIT_STEPS = 50


@dataclasses.dataclass(frozen=True)
class Study:
    """One grid of configurations, all renderers timed side by side at each point."""

    name: str
    size: int  # voxels per side of the built-in scene
    views: tuple[tuple[int, int], ...]  # (nu, nv) per configuration
    totals: tuple[int, ...]  # total resolution (square), split over the views
    bricks: tuple[int | str, ...]  # brick sizes of the bricked renderers ("auto" allowed)
    renderers: tuple[str, ...] = ("naive", "octree", "bricked")
    shading: tuple[bool, ...] = (False,)
    steps: int = 1  # orbit positions, evenly spread over the 50
    repeats: int = 1
    paper_bricks: tuple[int | str, ...] | None = None  # bricks for bricked-paper (default: bricks)

    def orbit_positions(self) -> list[int]:
        n = max(1, min(self.steps, ORBIT_STEPS))
        return [round(i * ORBIT_STEPS / n) % ORBIT_STEPS for i in range(n)]

    def points(self):
        """(views, total, shading) of every configuration."""
        for shading in self.shading:
            for total in self.totals:
                for views in self.views:
                    yield views, total, shading

    def renderer_runs(self) -> list[tuple[str, int | str | None]]:
        """(renderer, brick) pairs timed at each configuration, in interleaving order."""
        runs = []
        for r in self.renderers:
            if r not in RENDERERS:
                raise ValueError(f"unknown renderer {r!r}; choose from {sorted(RENDERERS)}")
            if r in BRICKED:
                bricks = (
                    self.bricks
                    if r == "bricked" or self.paper_bricks is None
                    else self.paper_bricks
                )
                runs += [(r, b) for b in bricks]
            else:
                runs.append((r, None))
        return runs

    def run_count(self) -> int:
        return (
            len(list(self.points()))
            * len(self.renderer_runs())
            * len(self.orbit_positions())
            * self.repeats
        )


def _v(*ns: int) -> tuple[tuple[int, int], ...]:
    return tuple((n, n) for n in ns)


PAPER_VIEWS = _v(1, 2, 4, 8, 16, 32)
PAPER_BRICKS: tuple[int | str, ...] = (16, 32, 64, 128, 256, 512, "auto")

PRESETS: dict[str, tuple[Study, ...]] = {
    # CI-sized smoke run: every code path, tiny sizes, well under 2 minutes on 2 cores.
    "quick": (
        Study(
            "sweep",
            size=64,
            views=_v(1, 4, 8),
            totals=(256,),
            bricks=(16, 32, "auto"),
            renderers=("naive", "octree", "bricked", "bricked-paper"),
            shading=(False, True),
            steps=2,
        ),
        Study(
            "headline",
            size=96,
            views=_v(16),
            totals=(512,),
            bricks=(32, "auto"),
            renderers=("naive", "octree", "bricked", "bricked-paper"),
        ),
    ),
    # About 6 minutes on this project's 2-core machine.
    "cpu": (
        # The headline: 512^3 FP32, 32^2 views, 1K^2 total.
        Study(
            "headline",
            size=512,
            views=_v(32),
            totals=(1024,),
            bricks=(32, 64, "auto"),
            renderers=("naive", "octree", "bricked", "bricked-paper"),
            paper_bricks=(32, 64),
            steps=2,
            repeats=3,
        ),
        # Figure 2 / 3 at 256^3: render time vs brick size per view count.
        Study(
            "sweep",
            size=256,
            views=_v(1, 4, 16, 32),
            totals=(1024,),
            bricks=(16, 32, 64, 128, 256),
            renderers=("octree", "bricked"),
        ),
        # Shading off and on at the same configurations: the shaded sample's cost over the flat
        # one's (3 repetitions: a single render's time swings widely on a shared machine).
        Study(
            "shading",
            size=256,
            views=_v(16, 32),
            totals=(1024,),
            bricks=(16, 32, 64),
            renderers=("octree", "bricked"),
            shading=(False, True),
            repeats=3,
        ),
        Study(
            "resolution",
            size=256,
            views=_v(32),
            totals=(2048,),
            bricks=(32, 64),
            renderers=("octree", "bricked"),
        ),
    ),
    # The GPU protocol: the FP32 supernova at 256^3 and 512^3, 32^2 views at 1K^2 and 4K^2
    # total, 64^3 bricks, medians of 3 after a warm-up; a few minutes on one GPU
    # (scripts/gpu-check.sh). The smaller volume first, so a run cut short keeps it.
    "gpu": (
        Study(
            "gpu-256",
            size=256,
            views=_v(32),
            totals=(1024, 4096),
            bricks=(64,),
            renderers=("naive", "octree", "bricked", "bricked-paper"),
            repeats=3,
        ),
        Study(
            "gpu-512",
            size=512,
            views=_v(32),
            totals=(1024, 4096),
            bricks=(64,),
            renderers=("naive", "octree", "bricked", "bricked-paper"),
            repeats=3,
        ),
    ),
    # The paper's full grid (for a GPU; days on a 2-core CPU).
    "paper": (
        Study(
            "paper",
            size=512,
            views=PAPER_VIEWS,
            totals=(1024, 2048, 4096),
            bricks=PAPER_BRICKS,
            renderers=("naive", "octree", "bricked", "bricked-paper"),
            shading=(False, True),
            steps=ORBIT_STEPS,
            repeats=3,
        ),
    ),
}


def preset(name: str) -> tuple[Study, ...]:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose from {sorted(PRESETS)}")
    return PRESETS[name]


#: The peer comparison of each preset (bench_quilt's arguments): a Looking
#: Glass Portrait quilt, 48 views of 420 x 560, of a 256^3 float32 volume.
#: None: the preset has none (VTK's CPU caster is no peer of a GPU run).
PEERS: dict[str, dict | None] = {
    "quick": dict(size=48, view_size=(42, 56)),
    "cpu": dict(size=256, view_size=(420, 560)),
    "gpu": None,
    "paper": dict(size=256, view_size=(420, 560)),
}

#: The streaming overlap measurement of each preset (stream_overlap.measure's arguments).
STREAMS: dict[str, dict | None] = {
    "quick": dict(size=48, steps=4, views=(4, 4), total=128),
    "cpu": dict(
        size=192, steps=8, views=(8, 8), total=512
    ),  # a source about as costly as the render
    "gpu": dict(size=192, steps=8, views=(32, 32), total=1024),
    "paper": dict(size=256, steps=16, views=(32, 32), total=1024),
}
