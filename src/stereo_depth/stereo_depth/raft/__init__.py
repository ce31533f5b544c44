"""RAFT-Stereo (Lipson, Teed, Deng, 3DV 2021) in plain torch; official checkpoints load unchanged.

    from stereo_depth.raft import RAFTStereoEstimator
    estimate = RAFTStereoEstimator('raftstereo-realtime.pth', threads=2)  # preset inferred from the file
    disparity = estimate(left_rgb, right_rgb)  # HxW float32, positive px, x_right = x_left - d

Public API:
    RAFTStereoConfig, PRESETS, preset(name)   options under the official names; 'middlebury', 'realtime'
    RAFTStereo, build(config), raft_stereo_middlebury(), raft_stereo_realtime()   untrained models
    load(path, config=None)   official .pth (with/without 'module.') or ours -> (model, metadata)
    save(model, path, **metadata)   our format: fp16 weights + config + metadata in one file
    RAFTStereoEstimator   the stereo_depth.estimator contract (pads to 32, crops back)

stereo_depth.raft.testing holds the seeded weights and inputs of the tests and the parity fixture.

Sign: the official forward returns the x-flow (negative disparity); everything here returns
positive disparity. Parity with the official code is tested (test_raft_parity.py).
"""
from .checkpoint import load, save
from .config import preset, PRESETS, RAFTStereoConfig
from .estimator import RAFTStereoEstimator
from .model import build, raft_stereo_middlebury, raft_stereo_realtime, RAFTStereo

__all__ = ['PRESETS', 'RAFTStereo', 'RAFTStereoConfig', 'RAFTStereoEstimator', 'build', 'load', 'preset',
           'raft_stereo_middlebury', 'raft_stereo_realtime', 'save']
