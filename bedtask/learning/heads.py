"""The heads trained on the extractor's features: the paper's :class:`Head` (two convolutions and two dense
layers) and the fully convolutional :class:`HeatmapHead` of the grasp network (a score per feature cell)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from bedtask.errors import ConfigError

#: Leaky-ReLU slope of the paper's layers.
LEAKY_SLOPE = 0.1


class Head(nn.Module):
    """The layers trained on top of the frozen extractor: two convolutions and two dense layers.

    ``conv(in_channels -> conv_channels[0], 3×3, stride conv_strides[0])``, ``conv(-> conv_channels[1],
    3×3, stride conv_strides[1])``, flatten, ``FC fc[0]``, ``FC fc[1]``, then a linear output of
    ``out_dim`` — leaky ReLU (slope 0.1) after each hidden layer, as in the paper (whose sizes are
    256, 256, 1024, 1024 on 14×14 YOLO features).  ``in_hw`` is the feature map's ``(height, width)``.
    ``dropout`` (default 0) is applied before each dense layer.
    """

    def __init__(
        self,
        in_channels: int,
        in_hw: tuple[int, int],
        out_dim: int,
        conv_channels: Sequence[int] = (64, 64),
        conv_strides: Sequence[int] = (2, 1),
        fc: Sequence[int] = (256, 256),
        negative_slope: float = LEAKY_SLOPE,
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        if len(conv_channels) != 2 or len(conv_strides) != 2 or len(fc) != 2:
            raise ConfigError("Head takes two conv_channels, two conv_strides and two fc sizes")
        h, w = (int(v) for v in in_hw)
        self.in_channels, self.in_hw, self.out_dim = int(in_channels), (h, w), int(out_dim)
        layers: list[nn.Module] = []
        ch = self.in_channels
        for c, s in zip(conv_channels, conv_strides, strict=True):
            layers += [nn.Conv2d(ch, int(c), 3, int(s), 1), nn.LeakyReLU(negative_slope, inplace=True)]
            ch = int(c)
            h, w = (h - 1) // int(s) + 1, (w - 1) // int(s) + 1
        self.conv = nn.Sequential(*layers)
        flat = ch * h * w
        dense: list[nn.Module] = []
        for n in fc:
            if dropout > 0:
                dense.append(nn.Dropout(dropout))
            dense += [nn.Linear(flat, int(n)), nn.LeakyReLU(negative_slope, inplace=True)]
            flat = int(n)
        self.fc = nn.Sequential(*dense)
        self.out = nn.Linear(flat, self.out_dim)

    def forward(self, features: Tensor) -> Tensor:
        """``(B, in_channels, H, W)`` features -> ``(B, out_dim)``."""
        if tuple(features.shape[-2:]) != self.in_hw or features.shape[1] != self.in_channels:
            raise ValueError(f"Head expects (B, {self.in_channels}, {self.in_hw[0]}, {self.in_hw[1]}) features, "
                             f"got {tuple(features.shape)}")
        return self.out(self.fc(torch.flatten(self.conv(features), 1)))


class HeatmapHead(nn.Module):
    """A fully convolutional pick-point head: a score for every feature cell, the pick point at the best one.

    ``conv(in_channels -> width, 3×3)`` then one 3×3 convolution of ``width`` channels per entry of
    ``dilations`` after the first (dilated, so that the last layer sees the context that tells one
    corner from another), leaky ReLU (slope 0.1) after each, and a 1×1 convolution to one score per
    cell.  The output of :meth:`forward` is the ``(B, h, w)`` score map; :meth:`decode` turns it into
    the normalised pick point ``(x/W - 0.5, y/H - 0.5)`` of the best-scoring cell, refined by a
    soft-argmax over its 3×3 neighbourhood (sub-cell precision), and :meth:`loss` is the Kullback-Leibler
    divergence of the softmax over all cells from a Gaussian of ``sigma`` cells around the label (the
    cross-entropy less the target's own entropy, so that a perfect score map has loss 0).
    With ``coords`` two channels holding each cell's x and y (in [-1, 1]) are appended to the features
    (CoordConv), so that the scores can depend on where a cell is in the image, not only on what it sees.

    Unlike regressing ``(x, y)`` with dense layers, which answers the *mean* of the places a label
    can be (between two corners, often on bare sheet), the score map picks the most likely one.

    With ``members`` K > 1 the head is an ensemble of K such score heads, initialised differently:
    :meth:`forward` returns their ``(B, K, h, w)`` score maps, :meth:`combine` averages them (the
    logits) into one ``(B, h, w)`` map, which :meth:`decode` decodes, and :meth:`loss` is the *sum*
    of the members' losses, so that each member trains exactly as it would alone on the same batches.
    """

    def __init__(
        self,
        in_channels: int,
        in_hw: tuple[int, int],
        out_dim: int = 2,
        width: int = 32,
        dilations: Sequence[int] = (1, 2, 4, 1),
        sigma: float = 1.0,
        coords: bool = False,
        members: int = 1,
        negative_slope: float = LEAKY_SLOPE,
    ) -> None:
        super().__init__()
        if int(out_dim) != 2:
            raise ConfigError("a heatmap head predicts a pick point (out_dim 2); the success network needs "
                              "the regression head")
        if not dilations or not all(isinstance(d, int) and d >= 1 for d in dilations):
            raise ConfigError(f"heatmap head dilations must be positive integers, got {tuple(dilations)}")
        if int(width) < 1 or not float(sigma) > 0:
            raise ConfigError(f"heatmap head width must be positive and sigma > 0, got {width}, {sigma}")
        if not isinstance(members, int) or members < 1:
            raise ConfigError(f"heatmap head members must be a positive integer, got {members!r}")
        self.in_channels, self.in_hw, self.out_dim = int(in_channels), tuple(int(v) for v in in_hw), 2
        self.sigma, self.coords, self.members = float(sigma), bool(coords), int(members)

        # the K members run as one network of grouped convolutions: member k owns channels k·width ...
        # (k+1)·width of every layer and score k, so the members never mix and each is initialised and trained
        # exactly as a head of its own.  With K = 1 these are a single head's layers (old checkpoints load).
        k, ch = self.members, self.in_channels + 2 * self.coords
        layers: list[nn.Module] = []
        for i, d in enumerate(dilations):
            layers += [nn.Conv2d(ch, k * int(width), 3, 1, int(d), dilation=int(d), groups=1 if i == 0 else k),
                       nn.LeakyReLU(negative_slope, inplace=True)]
            ch = k * int(width)
        self.body = nn.Sequential(*layers)
        self.score = nn.Conv2d(ch, k, 1, groups=k)
        h, w = self.in_hw
        self.register_buffer("_xs", (torch.arange(w, dtype=torch.float32) + 0.5) / w - 0.5, persistent=False)
        self.register_buffer("_ys", (torch.arange(h, dtype=torch.float32) + 0.5) / h - 0.5, persistent=False)
        grid = torch.stack([(2 * self._xs)[None, :].expand(h, w), (2 * self._ys)[:, None].expand(h, w)])
        self.register_buffer("_grid", grid[None].contiguous(), persistent=False)

    def forward(self, features: Tensor) -> Tensor:
        """``(B, in_channels, h, w)`` features -> ``(B, h, w)`` scores (logits of the softmax over cells), or
        ``(B, members, h, w)``, one map per member, for an ensemble."""
        if tuple(features.shape[-2:]) != self.in_hw or features.shape[1] != self.in_channels:
            raise ValueError(f"HeatmapHead expects (B, {self.in_channels}, {self.in_hw[0]}, {self.in_hw[1]}) "
                             f"features, got {tuple(features.shape)}")
        if self.coords:
            features = torch.cat([features, self._grid.expand(len(features), -1, -1, -1)], dim=1)
        scores = self.score(self.body(features))
        return scores[:, 0] if self.members == 1 else scores

    def combine(self, scores: Tensor) -> Tensor:
        """The one ``(B, h, w)`` score map of :meth:`forward`'s output: an ensemble's members' logits averaged."""
        return scores.mean(dim=1) if scores.dim() == 4 else scores

    def decode(self, scores: Tensor, tie: float = 0.0) -> Tensor:
        """``(B, h, w)`` scores (or an ensemble's ``(B, K, h, w)``, see :meth:`combine`) -> ``(B, 2)``
        normalised pick points: the best cell, refined over its 3×3.

        With ``tie`` > 0 every cell whose score lies within ``tie`` of the best counts as tied with it and the
        first of them in row-major order is taken, so that two cells which score alike up to float noise
        (another CPU's rounding) are not told apart by that noise (0: the best cell, the first of equal ones)."""
        scores = self.combine(scores)
        b, h, w = scores.shape
        flat = scores.reshape(b, -1)
        if tie > 0:  # argmax of a boolean mask: the first cell within `tie` of the best
            best = (flat >= flat.max(dim=1, keepdim=True).values - tie).to(torch.uint8).argmax(dim=1)
        else:
            best = flat.argmax(dim=1)
        cy, cx = best // w, best % w
        offs = torch.arange(-1, 2, device=scores.device)
        yy = (cy[:, None] + offs[None]).clamp(0, h - 1)  # (B, 3)
        xx = (cx[:, None] + offs[None]).clamp(0, w - 1)
        rows = torch.arange(b, device=scores.device)[:, None, None]
        win = scores[rows, yy[:, :, None], xx[:, None, :]]  # (B, 3, 3)
        # a clamped (repeated) border cell must not count twice
        valid = ((cy[:, None] + offs[None]) == yy)[:, :, None] & ((cx[:, None] + offs[None]) == xx)[:, None, :]
        p = torch.softmax(win.masked_fill(~valid, float("-inf")).reshape(b, 9), dim=1).reshape(b, 3, 3)
        x = (p * self._xs[xx][:, None, :]).sum(dim=(1, 2))
        y = (p * self._ys[yy][:, :, None]).sum(dim=(1, 2))
        return torch.stack([x, y], dim=1)

    def target(self, y: Tensor) -> Tensor:
        """``(B, 2)`` normalised labels -> ``(B, h·w)`` target distributions (a Gaussian of ``sigma`` cells)."""
        h, w = self.in_hw
        gx = (y[:, 0] + 0.5) * w - 0.5  # the label in cell units (cell centres at integers)
        gy = (y[:, 1] + 0.5) * h - 0.5
        cx = torch.arange(w, dtype=y.dtype, device=y.device)
        cy = torch.arange(h, dtype=y.dtype, device=y.device)
        g = torch.exp(-((cx[None, None, :] - gx[:, None, None]) ** 2 + (cy[None, :, None] - gy[:, None, None]) ** 2)
                      / (2 * self.sigma ** 2))
        g = g.reshape(len(y), -1)
        return g / g.sum(dim=1, keepdim=True).clamp_min(1e-12)

    def loss(self, scores: Tensor, y: Tensor) -> Tensor:
        """KL divergence of the softmax over cells from :meth:`target` (mean over the batch; 0 is perfect);
        for an ensemble's ``(B, K, h, w)`` scores, the sum of the K members' divergences."""
        t = self.target(y)
        if scores.dim() == 4:
            logp = torch.log_softmax(scores.reshape(len(scores), scores.shape[1], -1), dim=2)
            return (torch.special.xlogy(t, t)[:, None] - t[:, None] * logp).sum(dim=2).mean(dim=0).sum()
        logp = torch.log_softmax(scores.reshape(len(scores), -1), dim=1)
        return (torch.special.xlogy(t, t) - t * logp).sum(dim=1).mean()


#: Head types of the grasp network (the success network always uses :class:`Head`).
HEAD_TYPES = {"regression": Head, "heatmap": HeatmapHead}
