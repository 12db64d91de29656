#!/usr/bin/env python3
"""Test of convert_checkpoint.py: makes an official-style .pth of a tiny model
(the reference config A's weights, args as the official training script stores
them, CroCo-style without dec_blocks2), converts it, and checks the tensors,
the config and, when FLEETCAL_BIN names the fleetcal binary, that
`fleetcal infer` on the converted model reproduces the official outputs.

    python3 tools/convert_checkpoint_test.py [--fleetcal build/fleetcal]

Reads the reference data in testdata/dust3r/ of this repository.
"""

import argparse
import json
import math
import os
import struct
import subprocess
import sys
import tempfile

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import convert_checkpoint  # noqa: E402

REF = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "testdata", "dust3r")
DT = {"F32": torch.float32, "F64": torch.float64, "I64": torch.int64, "I32": torch.int32,
      "U8": torch.uint8, "F16": torch.float16}


def read_safetensors(path):
    with open(path, "rb") as f:
        raw = f.read()
    n = struct.unpack("<Q", raw[:8])[0]
    header = json.loads(raw[8:8 + n])
    meta = header.pop("__metadata__", {})
    out = {}
    for name, h in header.items():
        a, b = h["data_offsets"]
        buf = bytearray(raw[8 + n + a:8 + n + b])
        t = torch.frombuffer(buf, dtype=DT[h["dtype"]]) if buf else torch.empty(0, dtype=DT[h["dtype"]])
        out[name] = t.reshape(h["shape"]).clone()
    return out, meta


def check(cond, what):
    if not cond:
        raise AssertionError(what)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--fleetcal", default=os.environ.get("FLEETCAL_BIN", ""))
    a = p.parse_args()
    weights, _ = read_safetensors(os.path.join(REF, "A_weights.safetensors"))
    with open(os.path.join(REF, "A_config.json")) as f:
        want_args = json.load(f)["constructor_args"]
    # The official training script stores args.model as the constructor call it was given.
    model_args = ("AsymmetricCroCo3DStereo(pos_embed='RoPE100', patch_embed_cls='ManyAR_PatchEmbed', "
                  "img_size=(64, 64), head_type='linear', output_mode='pts3d', "
                  "depth_mode=('exp', -inf, inf), conf_mode=('exp', 1, inf), enc_embed_dim=96, "
                  "enc_depth=2, enc_num_heads=4, dec_embed_dim=64, dec_depth=2, dec_num_heads=4, "
                  "patch_size=16, landscape_only=True)")
    # A CroCo-style checkpoint lacks dec_blocks2 (the loader copies dec_blocks), so
    # make dec_blocks2 equal dec_blocks in the expected result.
    state = {k: v for k, v in weights.items() if not k.startswith("dec_blocks2.")}
    expected = dict(state)
    for k, v in state.items():
        if k.startswith("dec_blocks."):
            expected["dec_blocks2." + k[len("dec_blocks."):]] = v

    with tempfile.TemporaryDirectory() as tmp:
        pth = os.path.join(tmp, "tiny.pth")
        torch.save({"model": state, "args": argparse.Namespace(model=model_args), "epoch": 3}, pth)
        out = os.path.join(tmp, "tiny.safetensors")
        rc = convert_checkpoint.main([pth, out])
        check(rc == 0, "converter failed")
        got, meta = read_safetensors(out)
        check(set(got) == set(expected), "keys differ: %s" % sorted(set(got) ^ set(expected)))
        for k, v in expected.items():
            check(got[k].dtype == torch.float32 and torch.equal(got[k], v), "tensor differs: " + k)
        with open(os.path.join(tmp, "tiny.json")) as f:
            cfg = json.load(f)
        args = cfg["constructor_args"]
        check(args["patch_embed_cls"] == "PatchEmbedDust3R", "patch_embed_cls not replaced")
        check(args["landscape_only"] is False, "landscape_only not forced to False")
        check(args["depth_mode"][0] == "exp" and args["depth_mode"][1] == -math.inf, "depth_mode")
        for k in ("enc_embed_dim", "enc_depth", "dec_embed_dim", "dec_depth", "head_type"):
            check(args[k] == want_args[k], "config field " + k)
        check(json.loads(meta["dust3r_config"]) == cfg, "metadata config differs")

        # Bad inputs fail cleanly with exit code 2.
        bad = os.path.join(tmp, "bad.pth")
        torch.save({"model": state, "args": argparse.Namespace(model="os.system('x')")}, bad)
        check(convert_checkpoint.main([bad, os.path.join(tmp, "bad.safetensors")]) == 2,
              "a non-constructor model string must be refused")
        with open(bad, "wb") as f:
            f.write(b"not a checkpoint")
        check(convert_checkpoint.main([bad, os.path.join(tmp, "bad.safetensors")]) == 2,
              "a corrupt .pth must be an error")

        if a.fleetcal:
            # The converted model through fleetcal infer against the official outputs.
            io, _ = read_safetensors(os.path.join(REF, "A_io.safetensors"))
            if not torch.equal(expected["dec_blocks2.0.norm1.weight"],
                               weights["dec_blocks2.0.norm1.weight"]):
                out = os.path.join(tmp, "full.safetensors")
                torch.save({"model": weights, "args": argparse.Namespace(model=model_args)}, pth)
                check(convert_checkpoint.main([pth, out]) == 0, "converter failed")
            imgs = []
            for name in ("img1_u8", "img2_u8"):
                path = os.path.join(tmp, name + ".ppm")
                u8 = io[name]
                with open(path, "wb") as f:
                    f.write(b"P6\n%d %d\n255\n" % (u8.shape[1], u8.shape[0]))
                    f.write(u8.contiguous().numpy().tobytes())
                imgs.append(path)
            pred = os.path.join(tmp, "pred.safetensors")
            subprocess.run([a.fleetcal, "infer", "--model", out, "--no-resize", imgs[0], imgs[1],
                            "--out", pred, "--ply", os.path.join(tmp, "pred.ply")], check=True)
            got, _ = read_safetensors(pred)
            for k in ("pred1_pts3d", "pred1_conf", "pred2_pts3d_in_other_view", "pred2_conf"):
                d = (got[k] - io[k]).abs().max().item()
                print("fleetcal infer %s: max abs diff %.3g" % (k, d))
                check(d < 1e-4, "fleetcal infer output %s differs by %g" % (k, d))
    print("convert_checkpoint_test: ok")
    return 0


if __name__ == "__main__":
    sys.exit(main())
