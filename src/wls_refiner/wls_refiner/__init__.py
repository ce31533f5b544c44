"""Detection-guided adaptive WLS (paper section 2.3.2, eq. 8-10), ROS-free.

Its modules:

    weights     Λ (eq. 9) and S (eq. 10) maps from boxes and scores, edge weights w_pq from the guide
    solvers     exact sparse solve (the reference) and the fast separable solver (linear in pixels)
    refinement  refine(initial, guide, boxes, scores, ...) -> refined map, the entry point
"""
from wls_refiner.refinement import refine

__all__ = ['refine']
