"""weed_detector: MCS-YOLOv8 and YOLOv8n in plain torch (models first; training, evaluation,
export and the detector node build on them)."""
