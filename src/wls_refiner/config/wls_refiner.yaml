wls_refiner:
  ros__parameters:
    # λ_bg of eq. 9: smoothing weight outside detections (larger = smoother background).
    lambda_background: 20.0
    # λ_t of eq. 9: smoothing weight inside a detection of confidence 1 (<= lambda_background).
    lambda_target: 0.5
    # Eq. 10: data weight outside detections (inside: up to 1 with the score).
    s_min: 0.1
    # f of eq. 9, from a detection score to its smoothing reduction: linear, sqrt or square.
    confidence_mapping: linear
    # Detections below this score do not guide the refinement.
    min_score: 0.0
    # fast (separable, linear time) or exact (sparse direct solve; slow, offline).
    solver: fast
    # Fast solver: row/column pass pairs.
    iterations: 2
    # Exponent of the edge weight w = exp(-|ΔI|^alpha / sigma), ΔI in [0, 1].
    edge_alpha: 2.0
    # Sigma of the edge weight (smaller = stronger edge stops).
    edge_sigma: 0.01
    # CPU threads of the fast solver (at most the cores numba sees). 1: in the graph the other stages
    # keep the cores busy, and a second thread only waits for them (docs/results.md, real time).
    threads: 1
    # Messages per input kept while waiting for the same stamp on the others.
    sync_queue_size: 4
