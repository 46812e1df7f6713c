"""The networks' forward and backward passes by hand, into preallocated buffers (the update's fast path).

Autograd builds a graph per call and allocates every intermediate; at the paper's sizes
(minibatch 16, hidden 400-200-100-200-400) that bookkeeping is a large share of an
update's cost.  Here each layer is one ``addmm`` forward and, backward, one ``mm`` for the
weight gradient, one ``sum`` for the bias gradient and one ``mm`` plus the leaky-ReLU mask
for the input gradient, all written into buffers made once.  The maths is autograd's
(:meth:`abts.agent.ddpg.DDPG.update_autograd` is the reference, and ``tests/test_backprop.py`` holds
the two together over a few hundred updates).

:class:`FlatParameters` keeps a group of networks' parameters as views of one contiguous
tensor, gradients likewise, so that one fused Adam call and one ``lerp_`` (the soft update)
cover a whole group.  A weight is stored as its transpose, (in, out): the forward ``x @ W``
then reads it in the layout it multiplies by, not through a transposed view, which some
BLAS builds run slower; the forward runs more often than the input-gradient product, which
reads the transposed view instead.  The ``nn.Linear`` modules keep working unchanged (their
``weight`` is the (out, in) view), so ``state_dict``, policy files and ``module(x)`` see
the tensors of any ``nn.Linear``.
"""

from __future__ import annotations

import torch
from torch import nn

LEAK = 0.01  # nn.LeakyReLU's default negative slope (abts.agent.actor_critic uses the default)
_leaky_relu_ = torch._C._nn.leaky_relu_
_leaky_relu_backward = torch.ops.aten.leaky_relu_backward.grad_input
_tanh_backward = torch.ops.aten.tanh_backward.grad_input


def linears(*modules: nn.Module | None) -> list[nn.Linear]:
    return [layer for m in modules if m is not None for layer in m.net if isinstance(layer, nn.Linear)]


class FlatParameters:
    """The parameters of ``modules`` (actor or critics) moved into one tensor, with a gradient tensor of the same layout.

    ``parameter`` is what the optimiser steps; ``weights[i]`` (in, out), ``biases[i]`` and their gradients
    are views of layer i's slices.  The modules' own parameters become views of the same memory.
    """

    def __init__(self, *modules: nn.Module | None):
        layers = linears(*modules)
        total = sum(layer.weight.numel() + layer.bias.numel() for layer in layers)
        self.data, self.grad = torch.empty(total), torch.zeros(total)
        self.weights, self.biases, self.weight_grads, self.bias_grads = [], [], [], []
        offset = 0
        for layer in layers:
            out_features, in_features = layer.weight.shape
            weight = self.data[offset : offset + out_features * in_features].view(in_features, out_features)
            self.weight_grads.append(self.grad[offset : offset + weight.numel()].view(in_features, out_features))
            offset += weight.numel()
            bias = self.data[offset : offset + out_features]
            self.bias_grads.append(self.grad[offset : offset + out_features])
            offset += out_features
            with torch.no_grad():
                weight.copy_(layer.weight.t())
                bias.copy_(layer.bias)
            layer.weight.data, layer.bias.data = weight.t(), bias
            if layer.weight.requires_grad:  # module.parameters()' .grad read what update() wrote
                layer.weight.grad, layer.bias.grad = self.weight_grads[-1].t(), self.bias_grads[-1]
            self.weights.append(weight)
            self.biases.append(bias)
        self.parameter = nn.Parameter(
            self.data, requires_grad=any(p.requires_grad for m in modules if m is not None for p in m.parameters())
        )
        self.parameter.grad = self.grad
        self.layers = layers

    def pack(self, tensors: list[torch.Tensor]) -> torch.Tensor:
        """Per-parameter tensors in the modules' parameter order (weight (out, in), bias, …) as one flat tensor
        of this layout (autograd's gradients of the modules' parameters, say)."""
        if len(tensors) != 2 * len(self.layers):
            raise ValueError(f"{len(tensors)} tensors for {2 * len(self.layers)} parameters")
        parts = []
        for weight, bias in zip(tensors[0::2], tensors[1::2]):
            parts += [weight.t().reshape(-1), bias.reshape(-1)]
        return torch.cat(parts)

    def unpack(self, flat: torch.Tensor) -> list[torch.Tensor]:
        """The inverse of :meth:`pack`: a flat tensor of this layout as per-parameter tensors (copies)."""
        tensors, offset = [], 0
        for layer in self.layers:
            out_features, in_features = layer.weight.shape
            size = out_features * in_features
            tensors.append(flat[offset : offset + size].view(in_features, out_features).t().clone())
            tensors.append(flat[offset + size : offset + size + out_features].clone())
            offset += size + out_features
        return tensors


class Layers:
    """One network (``Actor.net`` or ``Critic.net``) forward and backward by hand, on a fixed input buffer.

    ``inputs`` (batch, in) is the buffer the forward always reads (a view of the caller's; the caller fills it).
    The forward keeps each hidden layer's leaky-ReLU output (computed in place); the backward reads
    them, so a backward belongs to the forward just before it on the same object.  Every view the passes
    use (transposes, slices) is made here once: at these sizes making a view costs as much as a small op.
    """

    def __init__(self, flat: FlatParameters, first: int, count: int, inputs: torch.Tensor):
        self.inputs = inputs
        self.weights = flat.weights[first : first + count]
        self.biases = flat.biases[first : first + count]
        self.weight_grads = flat.weight_grads[first : first + count]
        self.bias_grads = flat.bias_grads[first : first + count]
        widths = [w.shape[1] for w in self.weights]
        self.outputs = [torch.empty(len(inputs), width) for width in widths]
        self.grads = [torch.empty(len(inputs), width) for width in widths[:-1]]
        self._weights_t = [w.t() for w in self.weights]
        self._layer_inputs_t = [inputs.t(), *(out.t() for out in self.outputs[:-1])]
        self._layer_inputs = [inputs, *self.outputs[:-1]]
        # Each pass's per-layer operands as one tuple, in the order the pass visits the layers: the loops then
        # do no indexing of their own (at ~130 small ops per update, Python's share of each op counts).
        last = len(self.weights) - 1
        steps = enumerate(zip(self.weights, self.biases, self.outputs))
        self._forward_steps = [(bias, weight, out, i < last) for i, (weight, bias, out) in steps]
        self._backward_steps = [
            (
                self._layer_inputs_t[i],
                self.weight_grads[i],
                self.bias_grads[i],
                self._weights_t[i],
                self.grads[i - 1],
                self._layer_inputs[i],
            )
            for i in range(last, 0, -1)
        ]
        self._first_step = (self._layer_inputs_t[0], self.weight_grads[0], self.bias_grads[0])
        self._input_weights_t: dict[tuple, torch.Tensor] = {}  # d output / d some input columns, by their slice

    def forward(self) -> torch.Tensor:
        """The network's output for the rows of ``inputs`` (a buffer; overwritten by the next forward)."""
        h = self.inputs
        for bias, weight, out, hidden in self._forward_steps:
            torch.addmm(bias, h, weight, out=out)
            if hidden:
                _leaky_relu_(out, LEAK)
            h = out
        return h

    def backward(self, grad_output: torch.Tensor, weights: bool = True, input_columns: slice | None = None):
        """Back-propagate d loss / d output: into the weight and bias gradients if ``weights``, and, with
        ``input_columns``, return d loss / d those input columns (the critic's action column, say)."""
        g = grad_output
        for layer_input_t, weight_grad, bias_grad, weight_t, upstream, layer_input in self._backward_steps:
            if weights:
                torch.mm(layer_input_t, g, out=weight_grad)
                torch.sum(g, 0, out=bias_grad)
            torch.mm(g, weight_t, out=upstream)
            _leaky_relu_backward(upstream, layer_input, LEAK, True, grad_input=upstream)
            g = upstream
        if weights:
            layer_input_t, weight_grad, bias_grad = self._first_step
            torch.mm(layer_input_t, g, out=weight_grad)
            torch.sum(g, 0, out=bias_grad)
        if input_columns is None:
            return None
        key = (input_columns.start, input_columns.stop, input_columns.step)
        weight_t = self._input_weights_t.get(key)
        if weight_t is None:
            weight_t = self._input_weights_t[key] = self.weights[0][input_columns].t()
        return torch.mm(g, weight_t)


def tanh_backward(grad_output: torch.Tensor, tanh_output: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    """d loss / d x of ``y = tanh(x)`` from d loss / d y and y."""
    return _tanh_backward(grad_output, tanh_output, grad_input=out)


def adam_step(optimizer: torch.optim.Adam) -> None:
    """``optimizer.step()`` for a fused Adam over one parameter, without ``Optimizer.step``'s Python layer
    (hooks, grad checks, per-group bookkeeping), which at this size costs a good part of the kernel's own time.

    The same kernel and state as ``step()``, so checkpoints and ``state_dict`` are unchanged; any other
    optimiser falls back to ``step()``.
    """
    group = optimizer.param_groups[0]
    if (
        not group.get("fused")
        or len(optimizer.param_groups) > 1
        or len(group["params"]) > 1
        or group["amsgrad"]
        or group["maximize"]
        or group.get("decoupled_weight_decay")
    ):
        optimizer.step()
        return
    param = group["params"][0]
    state = optimizer.state[param]
    if not state:  # as Adam initialises a fused state on its first step
        with torch.inference_mode(False):  # plain tensors even inside DDPG.update: step() and checkpoints use them
            state["step"] = torch.zeros((), dtype=torch.float32)
            state["exp_avg"] = torch.zeros_like(param, memory_format=torch.preserve_format)
            state["exp_avg_sq"] = torch.zeros_like(param, memory_format=torch.preserve_format)
    state["step"].add_(1)
    beta1, beta2 = group["betas"]
    torch._fused_adam_(
        [param],
        [param.grad],
        [state["exp_avg"]],
        [state["exp_avg_sq"]],
        [],
        [state["step"]],
        amsgrad=False,
        lr=group["lr"],
        beta1=beta1,
        beta2=beta2,
        weight_decay=group["weight_decay"],
        eps=group["eps"],
        maximize=False,
        grad_scale=None,
        found_inf=None,
    )
