#!/usr/bin/env python3
"""Tiny ONNX models with exactly the interfaces of the public SAM2 exports (DESIGN.md 10), for
the tests of the ONNX backends. They compute nothing learned; they are built so a test can
check every transform around them:

- sam2_encoder.onnx: image f32 [1,3,1024,1024] -> high_res_feats_0 [1,32,256,256],
  high_res_feats_1 [1,64,128,128], image_embed [1,256,64,64] (channel means, pooled).
- sam2_decoder.onnx (samexporter layout): the three features + point_coords [L,P,2],
  point_labels [L,P], mask_input [L,1,256,256], has_mask_input [L] -> masks [L,3,256,256]:
  discs of radius 5, 10 and 20 low-res pixels around the first point (logits R^2 - d^2, plus
  has_mask_input * mask_input), iou_predictions [L,3] = [0.5, 0.9, 0.7] (the best is the
  radius-10 disc).
- sam2_decoder_orig.onnx: the variant with orig_im_size i32 [2] (h, w) that returns the masks
  resized to the full image [L,3,h,w].

- superpoint.onnx: image f32 [1,1,H,W] -> keypoints i64 [1,16,2] (x, y of the 16 darkest
  pixels, darkest first), scores f32 [1,16], descriptors f32 [1,16,256] (zeros).
- aliked.onnx: the same from image f32 [1,3,H,W] (channel mean), keypoints f32, descriptors
  [1,16,128].
- lightglue.onnx / lightglue_aliked.onnx: kpts0/kpts1 [1,N,2], desc0/desc1 [1,N,D] ->
  matches0 i64 [N,2] = (i, i), mscores0 f32 [N] = 1 (the ALIKED export names them matches
  and scores): keypoints matched by index, so a pattern whose brightness order survives a
  turn and a shift tests every transform around the matcher.

- superpoint_lightglue_fused.onnx (the LightGlue-ONNX pipeline export): images f32
  [2B,1,H,W] -> keypoints i64 [2B,16,2] (the 16 darkest pixels of each image, darkest first),
  matches i64 [16,3] = (0, i, i), mscores f32 [16] = 1: the same by-index match in one model.

- fp_refiner.onnx (Isaac ROS layout): input1 (rendered), input2 (observed) f32
  [N,160,160,6] -> output1 [N,3] = (0.1, 0, 0), output2 [N,3] = (0, 0, 0.5) for every
  hypothesis: a known update, so a test checks the pose update formula.
- fp_refiner_zero.onnx: the same with zero outputs (no update).
- fp_scorer.onnx: input1, input2 -> output1 [N] = -mean |input1 - input2| (the hypothesis whose
  rendering matches the observation best wins).
- fp_refiner_named.onnx: the render_input / transf_input naming variant of fp_refiner.

Run: .venv/bin/python scripts/make_onnx_fixtures.py tests/fixtures/onnx  (needs `onnx` from
PyPI). IR version 10: ONNX Runtime 1.31 reads up to 13, onnx 1.23 writes 14 by default.
"""
import sys
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

OPSET = 18


def save(graph, path):
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)],
                              producer_name="superpose-fixtures")
    model.ir_version = 10
    onnx.checker.check_model(model)
    onnx.save(model, path)


def const(name, array):
    return numpy_helper.from_array(np.asarray(array), name)


def encoder(path):
    n = []
    n.append(helper.make_node("ReduceMean", ["image", "ax1"], ["gray"], keepdims=1))
    for out, k, c in [("high_res_feats_0", 4, 32), ("high_res_feats_1", 8, 64), ("image_embed", 16, 256)]:
        n.append(helper.make_node("AveragePool", ["gray"], [out + "_p"], kernel_shape=[k, k], strides=[k, k]))
        n.append(helper.make_node("Expand", [out + "_p", out + "_shape"], [out]))
    inits = [const("ax1", np.array([1], np.int64)),
             const("high_res_feats_0_shape", np.array([1, 32, 1, 1], np.int64)),
             const("high_res_feats_1_shape", np.array([1, 64, 1, 1], np.int64)),
             const("image_embed_shape", np.array([1, 256, 1, 1], np.int64))]
    g = helper.make_graph(
        n, "sam2_encoder_fixture",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, 1024, 1024])],
        [helper.make_tensor_value_info("high_res_feats_0", TensorProto.FLOAT, [1, 32, 256, 256]),
         helper.make_tensor_value_info("high_res_feats_1", TensorProto.FLOAT, [1, 64, 128, 128]),
         helper.make_tensor_value_info("image_embed", TensorProto.FLOAT, [1, 256, 64, 64])],
        inits)
    save(g, path)


def decoder(path, orig):
    n = []
    # The first point of each label set, in low-res (256) pixels.
    n.append(helper.make_node("Slice", ["point_coords", "s0", "s1", "s_ax"], ["p0"]))      # [L,1,2]
    n.append(helper.make_node("Div", ["p0", "four"], ["p0l"]))
    n.append(helper.make_node("Split", ["p0l", "split2"], ["px", "py"], axis=2))          # [L,1,1] each
    n.append(helper.make_node("Unsqueeze", ["px", "ax3"], ["px4"]))                        # [L,1,1,1]
    n.append(helper.make_node("Unsqueeze", ["py", "ax3"], ["py4"]))
    n.append(helper.make_node("Sub", ["gx", "px4"], ["dx"]))                               # [L,1,1,256]
    n.append(helper.make_node("Sub", ["gy", "py4"], ["dy"]))                               # [L,1,256,1]
    n.append(helper.make_node("Mul", ["dx", "dx"], ["dx2"]))
    n.append(helper.make_node("Mul", ["dy", "dy"], ["dy2"]))
    n.append(helper.make_node("Add", ["dx2", "dy2"], ["d2"]))                              # [L,1,256,256]
    n.append(helper.make_node("Sub", ["r2", "d2"], ["discs"]))                             # [L,3,256,256]
    n.append(helper.make_node("Reshape", ["has_mask_input", "hm_shape"], ["hm"]))          # [L,1,1,1]
    n.append(helper.make_node("Mul", ["hm", "mask_input"], ["prior"]))
    n.append(helper.make_node("Add", ["discs", "prior"], ["low"]))
    # Keep the other inputs in the graph (as the real decoder uses them).
    for i, f in enumerate(["image_embed", "high_res_feats_0", "high_res_feats_1", "point_labels"]):
        n.append(helper.make_node("ReduceMax", [f], [f"m{i}"], keepdims=0))
        n.append(helper.make_node("Mul", [f"m{i}", "zero"], [f"z{i}"]))
    n.append(helper.make_node("Sum", ["z0", "z1", "z2", "z3"], ["zs"]))
    n.append(helper.make_node("Add", ["low", "zs"], ["low2"]))
    n.append(helper.make_node("Shape", ["point_coords"], ["pc_shape"]))
    n.append(helper.make_node("Slice", ["pc_shape", "z1d", "o1d"], ["L"]))
    n.append(helper.make_node("Concat", ["L", "three1d"], ["iou_shape"], axis=0))
    n.append(helper.make_node("Expand", ["iou_const", "iou_shape"], ["iou_predictions"]))
    inputs = [
        helper.make_tensor_value_info("image_embed", TensorProto.FLOAT, [1, 256, 64, 64]),
        helper.make_tensor_value_info("high_res_feats_0", TensorProto.FLOAT, [1, 32, 256, 256]),
        helper.make_tensor_value_info("high_res_feats_1", TensorProto.FLOAT, [1, 64, 128, 128]),
        helper.make_tensor_value_info("point_coords", TensorProto.FLOAT, ["L", "P", 2]),
        helper.make_tensor_value_info("point_labels", TensorProto.FLOAT, ["L", "P"]),
        helper.make_tensor_value_info("mask_input", TensorProto.FLOAT, ["L", 1, 256, 256]),
        helper.make_tensor_value_info("has_mask_input", TensorProto.FLOAT, ["L"]),
    ]
    if orig:
        inputs.append(helper.make_tensor_value_info("orig_im_size", TensorProto.INT32, [2]))
        n.append(helper.make_node("Cast", ["orig_im_size"], ["hw"], to=TensorProto.INT64))
        n.append(helper.make_node("Shape", ["low2"], ["low_shape"]))
        n.append(helper.make_node("Slice", ["low_shape", "z1d", "two1d"], ["lc"]))
        n.append(helper.make_node("Concat", ["lc", "hw"], ["sizes"], axis=0))
        n.append(helper.make_node("Resize", ["low2", "", "", "sizes"], ["masks"], mode="linear"))
        out_shape = ["L", 3, "H", "W"]
    else:
        n.append(helper.make_node("Identity", ["low2"], ["masks"]))
        out_shape = ["L", 3, 256, 256]
    g = np.arange(256, dtype=np.float32) + 0.5
    inits = [
        const("s0", np.array([0], np.int64)), const("s1", np.array([1], np.int64)),
        const("s_ax", np.array([1], np.int64)), const("four", np.array(4.0, np.float32)),
        const("split2", np.array([1, 1], np.int64)), const("ax3", np.array([3], np.int64)),
        const("gx", g.reshape(1, 1, 1, 256)), const("gy", g.reshape(1, 1, 256, 1)),
        const("r2", np.array([25.0, 100.0, 400.0], np.float32).reshape(1, 3, 1, 1)),
        const("hm_shape", np.array([-1, 1, 1, 1], np.int64)), const("zero", np.array(0.0, np.float32)),
        const("iou_const", np.array([[0.5, 0.9, 0.7]], np.float32)),
        const("z1d", np.array([0], np.int64)), const("o1d", np.array([1], np.int64)),
        const("two1d", np.array([2], np.int64)), const("three1d", np.array([3], np.int64)),
    ]
    graph = helper.make_graph(
        n, "sam2_decoder_fixture", inputs,
        [helper.make_tensor_value_info("masks", TensorProto.FLOAT, out_shape),
         helper.make_tensor_value_info("iou_predictions", TensorProto.FLOAT, ["L", 3])],
        inits)
    save(graph, path)


def darkest(image, flat_shape, keypoints):
    """Nodes giving `keypoints` (x, y) i64 [B,K,2] and `vals`: the K = `k` darkest pixels of
    each image in `image` [B,1,H,W] (0..1), darkest first. Uses the initialisers i3, i4, one,
    k, ax2 and the tensor `flat_shape` ([B, -1])."""
    return [
        helper.make_node("Shape", [image], ["shp"]),
        helper.make_node("Slice", ["shp", "i3", "i4"], ["wdim"]),
        helper.make_node("Sub", ["one", image], ["dark"]),
        helper.make_node("Reshape", ["dark", flat_shape], ["flat"]),
        helper.make_node("TopK", ["flat", "k"], ["vals", "idx"], axis=1),
        helper.make_node("Mod", ["idx", "wdim"], ["x"]),
        helper.make_node("Div", ["idx", "wdim"], ["y"]),
        helper.make_node("Unsqueeze", ["x", "ax2"], ["x3"]),
        helper.make_node("Unsqueeze", ["y", "ax2"], ["y3"]),
        helper.make_node("Concat", ["x3", "y3"], [keypoints], axis=2),
    ]


def extractor(path, channels, kdtype, dim, n=16):
    nodes = []
    if channels == 3:
        nodes.append(helper.make_node("ReduceMean", ["image", "ax1"], ["gray"], keepdims=1))
    else:
        nodes.append(helper.make_node("Identity", ["image"], ["gray"]))
    nodes += darkest("gray", "flat_shape", "kp_i64") + [
        helper.make_node("Identity", ["vals"], ["scores"]),
        helper.make_node("ConstantOfShape", ["desc_shape"], ["descriptors"],
                         value=helper.make_tensor("v", TensorProto.FLOAT, [1], [0.0])),
    ]
    if kdtype == TensorProto.INT64:
        nodes.append(helper.make_node("Identity", ["kp_i64"], ["keypoints"]))
    else:
        nodes.append(helper.make_node("Cast", ["kp_i64"], ["keypoints"], to=TensorProto.FLOAT))
    inits = [const("ax1", np.array([1], np.int64)), const("i3", np.array([3], np.int64)),
             const("i4", np.array([4], np.int64)), const("flat_shape", np.array([1, -1], np.int64)),
             const("k", np.array([n], np.int64)), const("ax2", np.array([2], np.int64)),
             const("desc_shape", np.array([1, n, dim], np.int64)),
             const("one", np.array(1.0, np.float32))]
    g = helper.make_graph(
        nodes, "extractor_fixture",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, channels, "H", "W"])],
        [helper.make_tensor_value_info("keypoints", kdtype, [1, n, 2]),
         helper.make_tensor_value_info("scores", TensorProto.FLOAT, [1, n]),
         helper.make_tensor_value_info("descriptors", TensorProto.FLOAT, [1, n, dim])],
        inits)
    save(g, path)


def lightglue(path, dim, names):
    m, sc = names
    nodes = [
        helper.make_node("Shape", ["kpts0"], ["s0"]),
        helper.make_node("Slice", ["s0", "i1", "i2"], ["n"]),
        helper.make_node("Squeeze", ["n"], ["n0"]),
        helper.make_node("Range", ["zero_i", "n0", "one_i"], ["r"]),
        helper.make_node("Unsqueeze", ["r", "ax1"], ["r2"]),
        helper.make_node("Concat", ["r2", "r2"], [m], axis=1),
        helper.make_node("Cast", ["r"], ["rf"], to=TensorProto.FLOAT),
        helper.make_node("Mul", ["rf", "zero_f"], ["z"]),
        helper.make_node("Add", ["z", "one_f"], ["s_raw"]),
    ]
    # Keep the other inputs in the graph.
    for i, t in enumerate(["kpts1", "desc0", "desc1"]):
        nodes.append(helper.make_node("ReduceMax", [t], [f"m{i}"], keepdims=0))
        nodes.append(helper.make_node("Mul", [f"m{i}", "zero_f"], [f"q{i}"]))
    nodes.append(helper.make_node("Sum", ["s_raw", "q0", "q1", "q2"], [sc]))
    inits = [const("i1", np.array([1], np.int64)), const("i2", np.array([2], np.int64)),
             const("zero_i", np.array(0, np.int64)), const("one_i", np.array(1, np.int64)),
             const("ax1", np.array([1], np.int64)), const("zero_f", np.array(0.0, np.float32)),
             const("one_f", np.array(1.0, np.float32))]
    g = helper.make_graph(
        nodes, "lightglue_fixture",
        [helper.make_tensor_value_info("kpts0", TensorProto.FLOAT, [1, "N", 2]),
         helper.make_tensor_value_info("kpts1", TensorProto.FLOAT, [1, "N1", 2]),
         helper.make_tensor_value_info("desc0", TensorProto.FLOAT, [1, "N", dim]),
         helper.make_tensor_value_info("desc1", TensorProto.FLOAT, [1, "N1", dim])],
        [helper.make_tensor_value_info(m, TensorProto.INT64, ["M", 2]),
         helper.make_tensor_value_info(sc, TensorProto.FLOAT, ["M"])],
        inits)
    save(g, path)


def fused(path, n=16):
    nodes = [
        helper.make_node("Shape", ["images"], ["shp_b"]),
        helper.make_node("Slice", ["shp_b", "i0", "i1"], ["bdim"]),
        helper.make_node("Concat", ["bdim", "minus1"], ["flat_shape"], axis=0),
    ] + darkest("images", "flat_shape", "keypoints") + [
        helper.make_node("Range", ["zero_i", "n_i", "one_i"], ["r"]),
        helper.make_node("Unsqueeze", ["r", "ax1"], ["r2"]),
        helper.make_node("Mul", ["r2", "zero_i"], ["z2"]),
        helper.make_node("Concat", ["z2", "r2", "r2"], ["matches"], axis=1),
        helper.make_node("Cast", ["r"], ["rf"], to=TensorProto.FLOAT),
        helper.make_node("Mul", ["rf", "zero_f"], ["zf"]),
        helper.make_node("Add", ["zf", "one"], ["mscores"]),
    ]
    inits = [const("i0", np.array([0], np.int64)), const("i1", np.array([1], np.int64)),
             const("i3", np.array([3], np.int64)), const("i4", np.array([4], np.int64)),
             const("minus1", np.array([-1], np.int64)), const("k", np.array([n], np.int64)),
             const("ax1", np.array([1], np.int64)), const("ax2", np.array([2], np.int64)),
             const("zero_i", np.array(0, np.int64)), const("one_i", np.array(1, np.int64)),
             const("n_i", np.array(n, np.int64)), const("zero_f", np.array(0.0, np.float32)),
             const("one", np.array(1.0, np.float32))]
    g = helper.make_graph(
        nodes, "fused_fixture",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, ["B2", 1, "H", "W"])],
        [helper.make_tensor_value_info("keypoints", TensorProto.INT64, ["B2", n, 2]),
         helper.make_tensor_value_info("matches", TensorProto.INT64, ["M", 3]),
         helper.make_tensor_value_info("mscores", TensorProto.FLOAT, ["M"])],
        inits)
    save(g, path)


def fp_refiner(path, dt, drot, names=("input1", "input2")):
    a, b = names
    nodes = [
        helper.make_node("Shape", [a], ["s"]),
        helper.make_node("Slice", ["s", "z1d", "o1d"], ["n"]),
        helper.make_node("Concat", ["n", "three1d"], ["shape3"], axis=0),
        helper.make_node("Expand", ["dt", "shape3"], ["e1"]),
        helper.make_node("Expand", ["drot", "shape3"], ["e2"]),
        helper.make_node("ReduceMax", [b], ["m"], keepdims=0),
        helper.make_node("Mul", ["m", "zero_f"], ["z"]),
        helper.make_node("Add", ["e1", "z"], ["output1"]),
        helper.make_node("Add", ["e2", "z"], ["output2"]),
    ]
    inits = [const("z1d", np.array([0], np.int64)), const("o1d", np.array([1], np.int64)),
             const("three1d", np.array([3], np.int64)), const("zero_f", np.array(0.0, np.float32)),
             const("dt", np.array([dt], np.float32)), const("drot", np.array([drot], np.float32))]
    g = helper.make_graph(
        nodes, "fp_refiner_fixture",
        [helper.make_tensor_value_info(a, TensorProto.FLOAT, ["N", 160, 160, 6]),
         helper.make_tensor_value_info(b, TensorProto.FLOAT, ["N", 160, 160, 6])],
        [helper.make_tensor_value_info("output1", TensorProto.FLOAT, ["N", 3]),
         helper.make_tensor_value_info("output2", TensorProto.FLOAT, ["N", 3])],
        inits)
    save(g, path)


def fp_scorer(path):
    nodes = [
        helper.make_node("Sub", ["input1", "input2"], ["d"]),
        helper.make_node("Abs", ["d"], ["ad"]),
        helper.make_node("ReduceMean", ["ad", "axes"], ["m"], keepdims=0),
        helper.make_node("Neg", ["m"], ["output1"]),
    ]
    inits = [const("axes", np.array([1, 2, 3], np.int64))]
    g = helper.make_graph(
        nodes, "fp_scorer_fixture",
        [helper.make_tensor_value_info("input1", TensorProto.FLOAT, ["N", 160, 160, 6]),
         helper.make_tensor_value_info("input2", TensorProto.FLOAT, ["N", 160, 160, 6])],
        [helper.make_tensor_value_info("output1", TensorProto.FLOAT, ["N"])],
        inits)
    save(g, path)


if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "tests/fixtures/onnx")
    out.mkdir(parents=True, exist_ok=True)
    encoder(out / "sam2_encoder.onnx")
    decoder(out / "sam2_decoder.onnx", orig=False)
    decoder(out / "sam2_decoder_orig.onnx", orig=True)
    extractor(out / "superpoint.onnx", 1, TensorProto.INT64, 256)
    extractor(out / "aliked.onnx", 3, TensorProto.FLOAT, 128)
    lightglue(out / "lightglue.onnx", 256, ("matches0", "mscores0"))
    lightglue(out / "lightglue_aliked.onnx", 128, ("matches", "scores"))
    fused(out / "superpoint_lightglue_fused.onnx")
    fp_refiner(out / "fp_refiner.onnx", [0.1, 0.0, 0.0], [0.0, 0.0, 0.5])
    fp_refiner(out / "fp_refiner_zero.onnx", [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    fp_refiner(out / "fp_refiner_named.onnx", [0.1, 0.0, 0.0], [0.0, 0.0, 0.5],
               names=("render_input", "transf_input"))
    fp_scorer(out / "fp_scorer.onnx")
    for p in sorted(out.glob("*.onnx")):
        print(f"{p}: {p.stat().st_size} bytes")
