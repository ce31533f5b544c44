"""RAFT-Stereo (Lipson, Teed, Deng, 3DV 2021) with the official state_dict layout.

Sign: the official forward returns the x-flow from left to right, which is the NEGATIVE
disparity; `RAFTStereo.forward` here returns the positive disparity (x_right = x_left - d).
"""
from __future__ import annotations

from collections.abc import Iterator
import copy

import torch
from torch import nn
import torch.nn.functional as F
from torch.nn.utils.fusion import fuse_conv_bn_eval

from .config import preset, RAFTStereoConfig
from .correlation import CorrelationPyramid
from .encoders import _Trunk, ContextEncoder, FeatureEncoder, ResidualBlock
from .update import MultiLevelUpdate


def convex_upsample(field: torch.Tensor, mask: torch.Tensor, factor: int) -> torch.Tensor:
    """Bx1xHxW field to Bx1x(factor*H)x(factor*W): each fine pixel a softmax-weighted mix of a 3x3 window."""
    batch, _, height, width = field.shape
    weights = torch.softmax(mask.view(batch, 1, 9, factor, factor, height, width), dim=2)
    window = F.unfold(factor * field, [3, 3], padding=1).view(batch, 1, 9, 1, 1, height, width)
    fine = torch.sum(weights * window, dim=2)
    return fine.permute(0, 1, 4, 2, 5, 3).reshape(batch, 1, factor * height, factor * width)


class RAFTStereo(nn.Module):
    """Images in, disparity out; `state_dict()` is the official checkpoints' layout (without 'module.')."""

    def __init__(self, config: RAFTStereoConfig | None = None) -> None:
        super().__init__()
        self.config = config = config or RAFTStereoConfig()
        dims = config.hidden_dims
        self.cnet = ContextEncoder(dims, config.context_norm, config.n_downsample)
        self.update_block = MultiLevelUpdate(config)
        self.context_zqr_convs = nn.ModuleList([nn.Conv2d(dims[i], 3 * dims[i], 3, padding=1)
                                                for i in range(config.n_gru_layers)])
        if config.shared_backbone:
            self.conv2 = nn.Sequential(ResidualBlock(128, 128, 'instance'), nn.Conv2d(128, 256, 3, padding=1))
        else:
            self.fnet = FeatureEncoder(config.n_downsample)

    def _encode(self, image1: torch.Tensor, image2: torch.Tensor) -> tuple[
            list[torch.Tensor], list[tuple[torch.Tensor, ...]], torch.Tensor, torch.Tensor]:
        """GRU hidden states and context terms per level (finest first), left and right features."""
        levels = self.config.n_gru_layers
        if self.config.shared_backbone:
            trunk = self.cnet.trunk(torch.cat([image1, image2]))
            fmap1, fmap2 = self.conv2(trunk).chunk(2)
            outputs = self.cnet.heads(trunk[:image1.shape[0]], levels)
        else:
            outputs = self.cnet.heads(self.cnet.trunk(image1), levels)
            fmap1, fmap2 = self.fnet(torch.cat([image1, image2])).chunk(2)
        net = [torch.tanh(hidden) for hidden, _ in outputs]
        # The GRU gates' context terms, computed once per pair instead of once per iteration.
        # Contiguous, so that the GRUs' convolutions can add them as they write (packed.conv_add).
        context = [tuple(term.contiguous(memory_format=torch.channels_last)
                         for term in conv(torch.relu(ctx)).split(conv.out_channels // 3, dim=1))
                   for (_, ctx), conv in zip(outputs, self.context_zqr_convs)]
        return net, context, fmap1.float(), fmap2.float()

    def _iterations(self, image1: torch.Tensor, image2: torch.Tensor, iters: int | None) -> Iterator[
            tuple[torch.Tensor, torch.Tensor]]:
        """After each update: the x-flow (negative disparity) at field resolution and the finest hidden state."""
        config = self.config
        iters = config.iters if iters is None else iters
        if iters < 1:
            raise ValueError(f'iters must be at least 1, got {iters}')
        if image1.shape != image2.shape or image1.ndim != 4 or image1.shape[1] != 3:
            raise ValueError(f'expected two Bx3xHxW images of one shape, got {tuple(image1.shape)} '
                             f'and {tuple(image2.shape)}')
        if image1.shape[2] % 32 or image1.shape[3] % 32:
            raise ValueError(f'image size {image1.shape[3]}x{image1.shape[2]} must be a multiple of 32; pad it')
        net, context, fmap1, fmap2 = self._encode(2 * (image1 / 255.0) - 1.0, 2 * (image2 / 255.0) - 1.0)
        corr_fn = CorrelationPyramid(fmap1, fmap2, config.corr_levels, config.corr_radius)
        levels, update = config.n_gru_layers, self.update_block
        # Tracked as the official x-flow (negative disparity) so the motion encoder sees its input.
        flow_x = torch.zeros_like(net[0][:, :1])
        for _ in range(iters):
            # As official: no gradient flows through an earlier iteration's estimate (a no-op in inference).
            flow_x = flow_x.detach()
            corr = corr_fn(flow_x)
            if config.slow_fast_gru and levels == 3:
                update(net, context, iter08=False, iter16=False, iter32=True)
            if config.slow_fast_gru and levels >= 2:
                update(net, context, iter08=False, iter16=True, iter32=levels == 3)
            update(net, context, corr, flow_x, iter16=levels >= 2, iter32=levels == 3)
            flow_x = flow_x + update.flow_head(net[0])
            yield flow_x, net[0]

    def _upsampled(self, flow_x: torch.Tensor, net08: torch.Tensor) -> torch.Tensor:
        """Positive disparity at input resolution from a field-resolution x-flow."""
        return -convex_upsample(flow_x, self.update_block.upsample_mask(net08), self.config.downsample_factor)

    def forward(self, image1: torch.Tensor, image2: torch.Tensor, iters: int | None = None) -> torch.Tensor:
        """Bx1xHxW positive left-view disparity in input pixels.

        image1, image2: Bx3xHxW left/right RGB as float 0..255 (normalised here, as official);
        H and W multiples of 32 (pad as the official demo does; see padding.py).
        iters: update iterations (default config.iters).
        """
        for flow_x, net08 in self._iterations(image1, image2, iters):
            pass
        # The mask only matters for the output, so it is computed once, after the last update.
        return self._upsampled(flow_x, net08)

    def forward_sequence(self, image1: torch.Tensor, image2: torch.Tensor,
                         iters: int | None = None) -> list[torch.Tensor]:
        """Every iteration's Bx1xHxW positive disparity, first to last, for training's sequence loss.

        Inputs as `forward`; the last element equals `forward`'s result.
        """
        return [self._upsampled(flow_x, net08) for flow_x, net08 in self._iterations(image1, image2, iters)]


def build(config: RAFTStereoConfig | str | None = None) -> RAFTStereo:
    """A RAFT-Stereo with fresh (untrained) weights for a configuration or preset name."""
    return RAFTStereo(preset(config) if isinstance(config, str) else config)


def raft_stereo_middlebury() -> RAFTStereo:
    """The default architecture (raftstereo-middlebury/-eth3d/-sceneflow.pth), untrained."""
    return build('middlebury')


def raft_stereo_realtime() -> RAFTStereo:
    """The realtime architecture (raftstereo-realtime.pth), untrained."""
    return build('realtime')


def fold_batch_norm(model: RAFTStereo) -> RAFTStereo:
    """An inference-only copy with every BatchNorm folded into the convolution before it.

    Same outputs to float32 round-off, fewer passes over the feature maps; its state_dict is
    no longer the official layout (save and load the unfolded model).
    """
    folded = copy.deepcopy(model).eval()
    identity = nn.Identity
    for module in folded.modules():
        if isinstance(module, _Trunk) and isinstance(module.norm1, nn.BatchNorm2d):
            module.conv1, module.norm1 = fuse_conv_bn_eval(module.conv1, module.norm1), identity()
        if isinstance(module, ResidualBlock) and isinstance(module.norm1, nn.BatchNorm2d):
            module.conv1, module.norm1 = fuse_conv_bn_eval(module.conv1, module.norm1), identity()
            module.conv2, module.norm2 = fuse_conv_bn_eval(module.conv2, module.norm2), identity()
            if module.downsample is not None:
                module.downsample = nn.Sequential(fuse_conv_bn_eval(*module.downsample), identity())
                module.norm3 = module.downsample[1]
    return folded
