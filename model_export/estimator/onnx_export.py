"""The float estimator as an ONNX graph, for robots that run it in their own stack (a ROS 2 node,
a companion computer) instead of on the slipsense node.

The graph maps the card's inputs in their physical non-dimensional units to its outputs, the
card's normalization included, and says whether each row lies inside the trained region:

    inputs        float32 (N, n_in)  the card's inputs, in card order
    outputs       float32 (N, 4)     xdot, y, xdot_next, y_next (non-dimensional)
    in_region     bool    (N,)       every input within [input_min, input_max] and the apex
                                     estimate (xdot, y) within the trained state range
                                     (card.state_box) (else: status 1)

Built from the stored weights with the onnx package's graph builders (no torch needed); tests
compare it with the torch network through onnxruntime.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

OPSET = 17
INPUT_NAME, OUTPUT_NAME, REGION_NAME = "inputs", "outputs", "in_region"


class OnnxExportError(ValueError):
    """The onnx package is missing, or the model cannot be written as ONNX."""


def onnx_bytes(model: Any) -> bytes:
    """A LoadedModel's float network as a serialized ONNX ModelProto."""
    try:
        import onnx
        from onnx import TensorProto, numpy_helper
    except ImportError:
        raise OnnxExportError("--onnx needs the onnx package (pip install onnx), which is not "
                              "installed") from None
    from slipsense.model_export.estimator.card import state_box

    card = model.card
    n_in, n_out = len(card["inputs"]), len(card["outputs"])
    box = state_box(card)

    def const(name: str, value: np.ndarray) -> Any:
        return numpy_helper.from_array(np.asarray(value, dtype=np.float32), name)

    inits = [const("input_mean", card["input_mean"]), const("input_std", card["input_std"]),
             const("output_mean", card["output_mean"]), const("output_std", card["output_std"]),
             const("input_min", card["input_min"]), const("input_max", card["input_max"])]
    nodes = [onnx.helper.make_node("Sub", [INPUT_NAME, "input_mean"], ["centred"]),
             onnx.helper.make_node("Div", ["centred", "input_std"], ["h0"])]
    layers = model.layers()
    for i, (w, b) in enumerate(layers):
        inits += [const(f"w{i}", w), const(f"b{i}", b)]
        last = i == len(layers) - 1
        out = "normalized" if last else f"a{i}"
        nodes.append(onnx.helper.make_node("Gemm", [f"h{i}", f"w{i}", f"b{i}"], [out], transB=1))
        if not last:
            nodes.append(onnx.helper.make_node("Relu", [out], [f"h{i + 1}"]))
    nodes += [onnx.helper.make_node("Mul", ["normalized", "output_std"], ["scaled"]),
              onnx.helper.make_node("Add", ["scaled", "output_mean"], [OUTPUT_NAME]),
              onnx.helper.make_node("GreaterOrEqual", [INPUT_NAME, "input_min"], ["above_min"]),
              onnx.helper.make_node("LessOrEqual", [INPUT_NAME, "input_max"], ["below_max"]),
              onnx.helper.make_node("And", ["above_min", "below_max"], ["inside"]),
              onnx.helper.make_node("Cast", ["inside"], ["inside_i"], to=TensorProto.INT32)]
    checks = ["inside_i"]
    if box is not None:  # the apex estimate inside the trained state range
        inits += [const("state_min", box[0]), const("state_max", box[1]),
                  numpy_helper.from_array(np.array([0], np.int64), "apex_start"),
                  numpy_helper.from_array(np.array([2], np.int64), "apex_end"),
                  numpy_helper.from_array(np.array([1], np.int64), "apex_axis")]
        nodes += [onnx.helper.make_node("Slice", [OUTPUT_NAME, "apex_start", "apex_end",
                                                  "apex_axis"], ["apex"]),
                  onnx.helper.make_node("GreaterOrEqual", ["apex", "state_min"], ["apex_above"]),
                  onnx.helper.make_node("LessOrEqual", ["apex", "state_max"], ["apex_below"]),
                  onnx.helper.make_node("And", ["apex_above", "apex_below"], ["apex_inside"]),
                  onnx.helper.make_node("Cast", ["apex_inside"], ["apex_i"],
                                        to=TensorProto.INT32)]
        checks.append("apex_i")
    nodes += [onnx.helper.make_node("Concat", checks, ["checks"], axis=1),
              onnx.helper.make_node("ReduceMin", ["checks"], ["inside_row"], axes=[1],
                                    keepdims=0),
              onnx.helper.make_node("Cast", ["inside_row"], [REGION_NAME], to=TensorProto.BOOL)]
    graph = onnx.helper.make_graph(
        nodes, f"slipsense_{card['name']}",
        [onnx.helper.make_tensor_value_info(INPUT_NAME, TensorProto.FLOAT, ["N", n_in])],
        [onnx.helper.make_tensor_value_info(OUTPUT_NAME, TensorProto.FLOAT, ["N", n_out]),
         onnx.helper.make_tensor_value_info(REGION_NAME, TensorProto.BOOL, ["N"])],
        initializer=inits)
    proto = onnx.helper.make_model(graph, opset_imports=[onnx.helper.make_opsetid("", OPSET)],
                              producer_name="slipsense")
    proto.ir_version = 8  # what onnxruntime releases of the last years all read
    onnx.helper.set_model_props(proto, {"inputs": ",".join(card["inputs"]),
                                   "outputs": ",".join(card["outputs"]),
                                   "weights_sha256": str(card["weights_sha256"])})
    onnx.checker.check_model(proto)
    return bytes(proto.SerializeToString())


def export_onnx(model: Any, out_dir: Path, name: str | None = None) -> Path:
    """Write OUT_DIR/NAME.onnx (complete or not at all); returns its path."""
    from slipsense.outputs import output_set

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{name or model.name}.onnx"
    output_set({path: onnx_bytes(model)})
    return path
