"""RAFT-Stereo configuration: the official argument names, typed, with the released presets."""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace

NORMS = ('batch', 'instance', 'group', 'none')


@dataclass(frozen=True)
class RAFTStereoConfig:
    """Architecture options under the names of the official `demo.py`/`train_stereo.py` arguments.

    hidden_dims: GRU hidden/context channels, official order (1/32, 1/16, 1/8 level first to last);
        the official layers only fit together when hidden_dims[0] == hidden_dims[2].
    corr_levels, corr_radius: correlation pyramid depth and lookup radius (2r+1 taps per level).
    n_downsample: disparity field at 1/2**n_downsample of the input resolution.
    n_gru_layers: GRU levels (1/8 .. 1/32 of the field's resolution chain), 1 to 3.
    shared_backbone: one trunk for context and features (the realtime model).
    slow_fast_gru: run the coarser GRUs more often than the finest one.
    context_norm: normalisation of the context encoder ('batch' in all released weights).
    iters: update iterations per call when the caller gives none (official: 32; realtime: 7).
    """

    hidden_dims: tuple[int, int, int] = (128, 128, 128)
    corr_levels: int = 4
    corr_radius: int = 4
    n_downsample: int = 2
    n_gru_layers: int = 3
    shared_backbone: bool = False
    slow_fast_gru: bool = False
    context_norm: str = 'batch'
    iters: int = 32

    def __post_init__(self) -> None:
        object.__setattr__(self, 'hidden_dims', tuple(int(d) for d in self.hidden_dims))
        if len(self.hidden_dims) != 3 or min(self.hidden_dims) < 1:
            raise ValueError(f'hidden_dims must be three positive channel counts, got {self.hidden_dims}')
        if self.hidden_dims[0] != self.hidden_dims[2]:
            raise ValueError(f'hidden_dims[0] must equal hidden_dims[2] (the official layers require it), '
                             f'got {self.hidden_dims}')
        for name, low, high in (('corr_levels', 1, 8), ('corr_radius', 0, 32), ('n_downsample', 0, 3),
                                ('n_gru_layers', 1, 3), ('iters', 1, 1000)):
            value = getattr(self, name)
            if not (isinstance(value, int) and low <= value <= high):
                raise ValueError(f'{name} must be an integer in [{low}, {high}], got {value!r}')
        if self.context_norm not in NORMS:
            raise ValueError(f'context_norm must be one of {NORMS}, got {self.context_norm!r}')

    @property
    def downsample_factor(self) -> int:
        """Input pixels per disparity-field pixel along each axis."""
        return 2 ** self.n_downsample

    @property
    def min_width(self) -> int:
        """Smallest (padded) input width whose coarsest correlation level is still one pixel wide."""
        return self.downsample_factor * 2 ** (self.corr_levels - 1)

    def to_dict(self) -> dict:
        values = asdict(self)
        values['hidden_dims'] = list(self.hidden_dims)
        return values

    @classmethod
    def from_dict(cls, values: dict) -> RAFTStereoConfig:
        unknown = set(values) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f'unknown RAFT-Stereo options: {sorted(unknown)}')
        return cls(**values)

    def with_options(self, **options) -> RAFTStereoConfig:
        """A copy with the given (non-None) options changed, e.g. from command-line flags."""
        return replace(self, **{k: v for k, v in options.items() if v is not None})


PRESETS: dict[str, RAFTStereoConfig] = {
    # raftstereo-middlebury/-eth3d/-sceneflow.pth: the official default arguments.
    'middlebury': RAFTStereoConfig(),
    # raftstereo-realtime.pth, run officially with 7 iterations.
    'realtime': RAFTStereoConfig(shared_backbone=True, n_downsample=3, n_gru_layers=2, slow_fast_gru=True,
                                 iters=7),
}


def preset(name: str) -> RAFTStereoConfig:
    """The configuration of a released model: 'middlebury' (the default set) or 'realtime'."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f'unknown RAFT-Stereo preset {name!r}; choose one of {sorted(PRESETS)}') from None
