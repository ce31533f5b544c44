"""The field trial's bed map: a top view of the bed with its plants, what became of them, and every shot's track."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from weed_eval.field_judge import TrialGeometry, Verdict


def plot_bed_map(verdict: Verdict, geometry: TrialGeometry, path: Path | str) -> None:
    """Write a PNG top view of the judged trial's bed in bed coordinates: world x, y (mm) at the trial's start.

    The bed is fixed in these coordinates, so a shot's fixed beam draws a short track on it as the bed
    slides underneath: drawn on the plane of the weed the shot served (the ground, world z = 0, when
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
    figure, axes = plt.subplots(figsize=(9, 6))
    for fate in verdict.plants:
        plant = fate.plant
        x, y = geometry.bed_xy(plant.position_camera, plant.stamp_ns, start_ns) * 1000
        if not plant.is_weed:
            axes.add_patch(Circle((x, y), plant.radius_m * 1000, fill=False, color='tab:blue', linewidth=1))
            axes.add_patch(Circle((x, y), (plant.radius_m + margin_m) * 1000, fill=False, color='tab:blue',
                                  linestyle='--', linewidth=1))
            axes.plot(x, y, '+', color='tab:blue', label='crop (footprint, + margin dashed)')
        elif fate.killed:
            axes.plot(x, y, 'o', color='tab:green', label='weed killed')
        elif fate.reachable:
            axes.plot(x, y, 'x', color='red', markersize=8, label='weed missed (reachable)')
        else:
            axes.plot(x, y, 'o', color='grey', fillstyle='none', label='weed out of reach')
    ground = geometry.camera.to_left_optical(np.zeros((1, 3)))[0]
    by_instance = {fate.plant.instance: fate.plant for fate in verdict.plants}
    for record in verdict.shots:
        shot = record.shot
        plane = ground if record.served is None else geometry.base_at(by_instance[record.served], shot.on_ns)
        point = geometry.beam_point(shot.pan, shot.tilt, plane)
        if point is None:
            continue
        track = np.array([geometry.bed_xy(point, stamp, start_ns) for stamp in (shot.on_ns, shot.off_ns)]) * 1000
        colour, label = ('red', 'shot hitting a crop') if record.crops_hit else ('black', 'shot track')
        axes.plot(track[:, 0], track[:, 1], '-', color=colour, linewidth=2, label=label)
        axes.plot(*track[0], '.', color=colour, markersize=3)
    handles, labels = axes.get_legend_handles_labels()
    unique = dict(zip(labels, handles))
    if unique:
        axes.legend(unique.values(), unique.keys(), fontsize=8, loc='best')
    axes.set_aspect('equal')
    axes.set_xlabel('bed x (mm, along the motion)')
    axes.set_ylabel('bed y (mm)')
    axes.set_title(_title(verdict.summary()), fontsize=10)
    axes.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def _title(summary: dict) -> str:
    miss = summary['mean_miss_mm']
    return (f"killed {summary['killed']} of {summary['weeds']} reachable weeds in {summary['duration_s']:.0f} s; "
            f"{summary['shots']} shots, {summary['wasted_shots']} wasted, {summary['crop_hits']} on a crop"
            + ('' if miss is None else f'; mean miss {miss:.1f} mm'))
