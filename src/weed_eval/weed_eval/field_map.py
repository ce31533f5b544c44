"""The field trial's bed map: a top view of the bed with its plants, what became of them, and every shot's track."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from weed_eval.field_judge import TrialGeometry, Verdict


SEGMENT_MM = 1000.0   # bed length per strip of the map


def plot_bed_map(verdict: Verdict, geometry: TrialGeometry, path: Path | str) -> None:
    """Write a PNG top view of the judged trial's bed in bed coordinates: world x, y (mm) at the trial's start.

    The bed is fixed in these coordinates, so a shot's fixed beam draws a short track on it as the bed
    slides underneath (a sweep that rides on its plant, hardly any): from the beam's point as it came on
    to where it went off, drawn on the plane of the weed the shot served (the ground, world z = 0, when
    it served none), red where the shot hit a crop. Weeds: killed (green, filled), reachable and
    missed (red x), unreachable (grey); crops: their footprint and, dashed, the footprint plus the
    judge's crop margin around it.
    """
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot as plt
    from matplotlib.patches import Circle

    start_ns = verdict.span[0]
    margin_m = verdict.settings.crop_margin_m
    by_instance = {fate.plant.instance: fate.plant for fate in verdict.plants}
    places = {fate.plant.instance: geometry.bed_xy(fate.plant.position_camera, fate.plant.stamp_ns, start_ns) * 1000
              for fate in verdict.plants}
    ground = geometry.camera.to_left_optical(np.zeros((1, 3)))[0]
    tracks = []
    for record in verdict.shots:
        shot = record.shot
        plane = ground if record.served is None else geometry.base_at(by_instance[record.served], shot.on_ns)
        ends = [(stamp, geometry.beam_point(*shot.angles_at((stamp - shot.on_ns) / 1e9), plane))
                for stamp in (shot.on_ns, shot.off_ns)]
        if all(point is not None for _, point in ends):
            tracks.append((np.array([geometry.bed_xy(point, stamp, start_ns) for stamp, point in ends]) * 1000,
                           bool(record.crops_hit)))
    xs = [x for x, _ in places.values()] or [0.0]
    ys = [y for _, y in places.values()] or [0.0]
    # A long bed is cut into strips of SEGMENT_MM stacked top to bottom, so that plants stay visible.
    low = min(xs) - 50
    strips = max(1, math.ceil((max(xs) + 50 - low) / SEGMENT_MM))
    figure, rows = plt.subplots(strips, 1, figsize=(12, 1.2 + 2.2 * strips), squeeze=False)
    for index, axes in enumerate(rows[:, 0]):
        for fate in verdict.plants:
            x, y = places[fate.plant.instance]
            if not fate.plant.is_weed:
                axes.add_patch(Circle((x, y), fate.plant.radius_m * 1000, fill=False, color='tab:blue', linewidth=1))
                axes.add_patch(Circle((x, y), (fate.plant.radius_m + margin_m) * 1000, fill=False, color='tab:blue',
                                      linestyle='--', linewidth=1))
                axes.plot(x, y, '+', color='tab:blue', label='crop (footprint, + margin dashed)')
            elif fate.killed:
                axes.plot(x, y, 'o', color='tab:green', label='weed killed')
            elif fate.reachable:
                axes.plot(x, y, 'x', color='red', markersize=8, label='weed missed (reachable)')
            else:
                axes.plot(x, y, 'o', color='grey', fillstyle='none', label='weed out of reach or near a crop')
        for track, on_crop in tracks:
            colour, label = ('red', 'shot hitting a crop') if on_crop else ('black', 'shot track')
            axes.plot(track[:, 0], track[:, 1], '-', color=colour, linewidth=2, label=label)
            axes.plot(*track[0], '.', color=colour, markersize=3)
        axes.set_xlim(low + index * SEGMENT_MM, low + (index + 1) * SEGMENT_MM)
        axes.set_ylim(min(ys) - 60, max(ys) + 60)
        axes.set_aspect('equal')
        axes.set_ylabel('bed y (mm)')
        axes.grid(alpha=0.3)
    rows[-1, 0].set_xlabel('bed x (mm, along the motion)')
    handles, labels = rows[0, 0].get_legend_handles_labels()
    unique = dict(zip(labels, handles))
    if unique:
        figure.legend(unique.values(), unique.keys(), fontsize=8, loc='lower center', ncol=3)
    rows[0, 0].set_title(_title(verdict.summary()), fontsize=10)
    figure.tight_layout(rect=(0, 0.06 if strips > 1 else 0.1, 1, 1))
    figure.savefig(path, dpi=110)
    plt.close(figure)


def _title(summary: dict) -> str:
    miss = summary['mean_miss_mm']
    return (f"killed {summary['killed']} of {summary['weeds']} reachable weeds in {summary['duration_s']:.0f} s; "
            f"{summary['shots']} shots, {summary['wasted_shots']} wasted, {summary['crop_hits']} on a crop"
            + ('' if miss is None else f'; mean miss {miss:.1f} mm'))
