"""Inference of the surrogate network in ONNX Runtime: export from torch, sessions, one call.

Why not torch at inference (measured on this project's 2-core machine, one thread, the
shipped architecture, 23 candidates; ``benchmarks/bench_planner.py``): the network is a
few hundred tiny operators, so the per-operator overhead is the cost. Eager torch took
7 ms, the frozen TorchScript trace 0.7-0.8 ms, ONNX Runtime with a dynamic batch 0.65 ms
and with the batch fixed at the candidate count 0.45-0.5 ms, because the shape arithmetic
of the attention layers (about 350 of the 500 nodes) is folded into constants. A fixed
batch is what the planner asks for: every plan call evaluates the same candidate set.
``make_session(..., batch=n)`` fixes the symbolic batch dimension with
``SessionOptions.add_free_dimension_override_by_name``; ``batch=None`` keeps it free for
the evaluation of whole datasets.

The export uses ``torch.onnx.export`` (the TorchScript-based exporter, opset 17, a
dynamic batch axis named ``n``). Only the training side imports torch.
"""
from __future__ import annotations

import io

import numpy as np

__all__ = ["export_onnx", "make_session", "BATCH_AXIS", "INPUT", "OUTPUT"]

BATCH_AXIS = "n"  # the name of the symbolic batch dimension in the exported graph
INPUT = "features"  # (n, 6) min-max scaled features (stplan.stability.features.FEATURES), float32
OUTPUT = "outputs"  # (n, 2): standardised LTR_max, failure logit
OPSET = 17


def export_onnx(net) -> bytes:
    """The ONNX model (bytes) of an eval-mode :class:`~stplan.stability.model.LTRTransformer`."""
    import warnings

    import torch

    net = net.float().eval()
    example = torch.full((23, net.config.n_features), 0.5)
    buf = io.BytesIO()
    # not under no_grad: there torch's encoder layers take a fused fast path that has no ONNX export
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the exporter's notes on traced shape checks and its deprecation
        torch.onnx.export(net, (example,), buf, input_names=[INPUT], output_names=[OUTPUT],
                          dynamic_axes={INPUT: {0: BATCH_AXIS}, OUTPUT: {0: BATCH_AXIS}}, opset_version=OPSET,
                          dynamo=False)
    return buf.getvalue()


def make_session(model: bytes, batch: int | None = None, threads: int = 1):
    """An ONNX Runtime CPU session for ``model``; ``batch`` fixes the batch size (faster), None keeps it free.

    One intra-op thread by default: a 23-row forward pass gains nothing from more, and a
    batch study runs one process per core.
    """
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.log_severity_level = 3  # errors only: its notes go to stderr otherwise
    if batch is not None:
        so.add_free_dimension_override_by_name(BATCH_AXIS, int(batch))
    return ort.InferenceSession(model, so, providers=["CPUExecutionProvider"])


def run(session, Xn: np.ndarray) -> np.ndarray:
    """The ``(n, 2)`` raw outputs of the network for scaled features ``Xn``."""
    return session.run(None, {INPUT: np.ascontiguousarray(Xn, dtype=np.float32)})[0]
