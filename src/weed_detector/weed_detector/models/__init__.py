from weed_detector.models.base_net import base_net, BaseNet, BaseNetConfig
from weed_detector.models.baselines import baseline, BaselineConfig, BaselineDetector
from weed_detector.models.baselines import BUILDERS as BASELINES
from weed_detector.models.yolo import ablation_config, Detector, DetectorConfig, mcs_yolov8, WEED_CLASSES, yolov8n

__all__ = ['BASELINES', 'WEED_CLASSES', 'BaseNet', 'BaseNetConfig', 'BaselineConfig', 'BaselineDetector', 'Detector',
           'DetectorConfig', 'ablation_config', 'base_net', 'baseline', 'mcs_yolov8', 'yolov8n']
