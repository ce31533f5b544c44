"""Stereo depth for weedbot: camera, calibration, rectification, disparity estimation.

ROS-free cores (importable without ROS running):
    stereo_depth.estimator      the contract every disparity backend keeps
    stereo_depth.raft           RAFT-Stereo (torch), official checkpoints load unchanged
    stereo_depth.sgbm           OpenCV StereoSGBM, the classical baseline
    stereo_depth.metrics        EPE, bad-N px, D1
    stereo_depth.calibration    chessboard / ChArUco stereo calibration, CameraInfo YAML
    stereo_depth.rectification  rectification maps from a calibrated pair
    stereo_depth.oakd           depthai (OAK-D-SR) frames and calibration to ROS messages
    stereo_depth.stage          the disparity node's work: CameraInfo to geometry, a processing scale
Nodes: camera_node, rectify_node, disparity_node.
"""
