detector:
  ros__parameters:
    # Checkpoint file (weed-detector train output); '' = the shipped MCS-YOLOv8 trained on simulated scenes.
    weights: ''
    # Inference engine, torch or onnxruntime (runs the .onnx beside the weights, exported at start when missing).
    backend: torch
    # Torch device ('cpu', 'cuda', 'cuda:1'); onnxruntime runs on the CPU.
    device: cpu
    # Torch CPU threads.
    threads: 2
    # Square network input in pixels (multiple of 32); 0 = the checkpoint's.
    image_size: 0
    # Minimum class score of a published detection.
    confidence_threshold: 0.25
    # IoU above which NMS suppresses a same-class box.
    iou_threshold: 0.45
    # Most detections per image.
    max_detections: 100
    # Also publish detections/image with the boxes drawn.
    publish_annotated: false
