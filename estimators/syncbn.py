"""BatchNorm over the global batch for CPU training processes (gloo).

torch's ``SyncBatchNorm`` runs only on CUDA, and ``DistributedDataParallel`` refuses it on
CPU. Without it each CPU process normalises its own share of the batch, so N processes do
not take the step one process takes with the global batch. :class:`GroupBatchNorm` does the
same as ``SyncBatchNorm`` with plain collectives: in training each forward all-reduces the
per-channel sum, sum of squares and count, and each backward the two sums the input
gradient needs; in evaluation it is ordinary BatchNorm on the running statistics.

Parameters and buffers keep BatchNorm's names, so checkpoints load into the plain network.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.distributed as dist
from torch import Tensor, nn
from torch.autograd.function import FunctionCtx
from torch.nn.modules.batchnorm import _BatchNorm


def _per_channel(t: Tensor) -> Tensor:
    """(N, C, ...) → (C, N·...) so that statistics run over dim 1."""
    return t.transpose(0, 1).reshape(t.shape[1], -1)


def _shape(v: Tensor, like: Tensor) -> Tensor:
    return v.reshape(1, -1, *([1] * (like.dim() - 2)))


class _GroupNormFn(torch.autograd.Function):
    """Batch normalisation whose statistics (and their gradients) cover every rank's rows."""

    @staticmethod
    def forward(
        ctx: FunctionCtx, x: Tensor, weight: Tensor, bias: Tensor, eps: float
    ) -> tuple[Tensor, Tensor, Tensor]:
        # Float64 sums: E[x²] - E[x]² loses digits in float32 when |mean| >> std.
        flat = _per_channel(x.double())
        stats = torch.cat([flat.sum(1), (flat * flat).sum(1), flat.new_tensor([flat.shape[1]])])
        dist.all_reduce(stats)
        c = x.shape[1]
        count = stats[-1]
        mean = stats[:c] / count
        var = (stats[c : 2 * c] / count - mean * mean).clamp_min(0.0)
        inv_std = torch.rsqrt(var + eps).float()
        xhat = (x.float() - _shape(mean.float(), x)) * _shape(inv_std, x)
        ctx.save_for_backward(xhat, weight, inv_std, count.float())
        y = xhat * _shape(weight, x) + _shape(bias, x)
        unbiased = var * count / (count - 1).clamp_min(1.0)
        mean, unbiased = mean.float(), unbiased.float()
        ctx.mark_non_differentiable(mean, unbiased)
        return y.to(x.dtype), mean, unbiased

    @staticmethod
    def backward(ctx: Any, *grads: Tensor) -> tuple[Tensor | None, ...]:
        g = grads[0].float()
        xhat, weight, inv_std, count = ctx.saved_tensors
        g_flat, gx_flat = _per_channel(g), _per_channel(g * xhat)
        local = torch.cat([g_flat.sum(1), gx_flat.sum(1)])
        grad_bias, grad_weight = local[: len(weight)].clone(), local[len(weight) :].clone()
        dist.all_reduce(local)  # d(Σ over all ranks' losses) needs the global sums
        c = len(weight)
        mean_g, mean_gx = local[:c] / count, local[c:] / count
        dx = (g - _shape(mean_g, g) - xhat * _shape(mean_gx, g)) * _shape(weight * inv_std, g)
        return dx.to(grads[0].dtype), grad_weight, grad_bias, None


class GroupBatchNorm(_BatchNorm):
    """BatchNorm (1d/2d/3d) whose training statistics span the process group's batch."""

    def _check_input_dim(self, input: Tensor) -> None:
        if input.dim() < 2:
            raise ValueError(f"expected at least 2D input (got {input.dim()}D input)")

    def forward(self, input: Tensor) -> Tensor:
        """Normalise ``input`` (N, C, ...); see the module docstring."""
        self._check_input_dim(input)
        if not (self.training and dist.is_initialized() and dist.get_world_size() > 1):
            return super().forward(input)
        if not self.affine or not self.track_running_stats or self.momentum is None:
            raise ValueError("GroupBatchNorm needs affine=True, running stats and a momentum")
        assert self.weight is not None and self.bias is not None
        assert self.running_mean is not None and self.running_var is not None
        y, mean, var = _GroupNormFn.apply(  # type: ignore[no-untyped-call]
            input, self.weight, self.bias, self.eps
        )
        with torch.no_grad():
            m = self.momentum
            self.running_mean.mul_(1 - m).add_(mean.to(self.running_mean.dtype), alpha=m)
            self.running_var.mul_(1 - m).add_(var.to(self.running_var.dtype), alpha=m)
            if self.num_batches_tracked is not None:
                self.num_batches_tracked.add_(1)
        out: Tensor = y
        return out


def convert(module: nn.Module) -> nn.Module:
    """``module`` with every BatchNorm replaced by a :class:`GroupBatchNorm` sharing its
    parameters and buffers (a new root if ``module`` itself is one)."""
    if isinstance(module, _BatchNorm) and not isinstance(module, GroupBatchNorm):
        new = GroupBatchNorm(
            module.num_features,
            module.eps,
            module.momentum,
            module.affine,
            module.track_running_stats,
        )
        if module.affine:
            new.weight, new.bias = module.weight, module.bias
        new.running_mean, new.running_var = module.running_mean, module.running_var
        new.num_batches_tracked = module.num_batches_tracked
        new.train(module.training)
        return new
    for name, child in list(module.named_children()):
        module.add_module(name, convert(child))
    return module
