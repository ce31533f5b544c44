detector:
  ros__parameters:
    # Checkpoint file (weed-detector train output); '' = the shipped MCS-YOLOv8 trained on simulated scenes.
    weights: ''
    # Inference engine: onnxruntime (the .onnx beside the weights, exported at start when missing or older than
    # them), torch, or auto (onnxruntime where it is installed, else torch).
    backend: auto
    # onnxruntime: the int8 graph beside the weights (.int8.onnx, from weed-detector export --int8).
    int8: false
    # Torch device ('cpu', 'cuda', 'cuda:1'); onnxruntime runs on the CPU.
    device: cpu
    # CPU threads of torch or ONNX Runtime.
    threads: 2
    # Network input's long side in pixels (multiple of 32); 0 = the checkpoint's.
    image_size: 0
    # Letterbox to the image's aspect (the short side padded to a multiple of 32), not to a square.
    rect: true
    # Minimum class score of a published detection.
    confidence_threshold: 0.25
    # A crop's minimum score: a box whose crop score reaches it is published as a crop too, whichever
    # class scores higher (the plant is then a crop, never a target). Below confidence_threshold it keeps
    # a crop seen with some doubt clear of the beam, at the cost of weeds next to it.
    crop_confidence_threshold: 0.25
    # IoU above which NMS suppresses a same-class box.
    iou_threshold: 0.45
    # Most detections per image.
    max_detections: 100
    # Base refiner: estimates each weed's base again from a crop of its box (BaseNet). A checkpoint
    # (weed-detector base-train) or shipped name (sim-base); auto = the shipped one that goes with the
    # shipped weights (sim: sim-base, none for others); '' or none = the detector's own keypoint.
    base_refiner: auto
    # Quarter turns of each crop whose bases the refiner averages (1, 2 or 4): more is closer to the
    # base and costs one forward pass per turn.
    base_refiner_turns: 4
    # Also publish detections/image with the boxes drawn.
    publish_annotated: false
