from weed_detector.models.yolo import (WEED_CLASSES, Detector, DetectorConfig, ablation_config, mcs_yolov8,
                                       yolov8n)

__all__ = ['WEED_CLASSES', 'Detector', 'DetectorConfig', 'ablation_config', 'mcs_yolov8', 'yolov8n']
