#!/usr/bin/env python3
"""Converts an official DUSt3R checkpoint (.pth) to safetensors + a config JSON.

    python3 tools/convert_checkpoint.py DUSt3R_ViTLarge_BaseDecoder_512_dpt.pth \
        dust3r_vitl512.safetensors [--config dust3r_vitl512.json]

The official checkpoints are `{'model': state_dict, 'args': argparse.Namespace}`
whose `args.model` is the constructor call, e.g.
`AsymmetricCroCo3DStereo(pos_embed='RoPE100', patch_embed_cls='ManyAR_PatchEmbed',
img_size=(512, 512), head_type='dpt', ..., landscape_only=False)`. As the
official `load_model`, ManyAR_PatchEmbed becomes PatchEmbedDust3R and
landscape_only becomes False; as its `load_state_dict`, a checkpoint without
`dec_blocks2.*` gets a copy of `dec_blocks.*`. The constructor arguments are
read with `ast` (never `eval`). The state_dict keys are kept as they are, so
`fleetcal` names any key that does not fit the configuration.

The output holds every tensor as float32 (or --dtype), and the config JSON both
in the file beside it and in the safetensors metadata (`dust3r_config`), so
`fleetcal infer --model OUT.safetensors` needs no --config.

Needs only Python 3 and PyTorch (Debian's python3-torch). Note that loading a
.pth runs pickle: convert only checkpoints you trust.
"""

import argparse
import ast
import json
import math
import os
import struct
import sys

import torch

DTYPES = {
    torch.float32: "F32",
    torch.float16: "F16",
    torch.bfloat16: "BF16",
    torch.float64: "F64",
    torch.int64: "I64",
    torch.int32: "I32",
    torch.uint8: "U8",
    torch.bool: "BOOL",
}

# CroCoNet / AsymmetricCroCo3DStereo constructor arguments that fleetcal reads.
KNOWN_ARGS = {
    "img_size", "patch_size", "enc_embed_dim", "enc_depth", "enc_num_heads",
    "dec_embed_dim", "dec_depth", "dec_num_heads", "mlp_ratio", "norm_im2_in_dec",
    "pos_embed", "patch_embed_cls", "head_type", "output_mode", "depth_mode",
    "conf_mode", "landscape_only", "freeze", "mask_ratio",
}


def literal(node):
    """ast node -> Python value for literals, tuples/lists, -x, inf, True/False/None."""
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, (ast.Tuple, ast.List)):
        return [literal(e) for e in node.elts]
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        v = literal(node.operand)
        return -v if isinstance(node.op, ast.USub) else v
    if isinstance(node, ast.Name):
        names = {"inf": math.inf, "True": True, "False": False, "None": None}
        if node.id in names:
            return names[node.id]
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "float":
        return float(literal(node.args[0]))
    raise ValueError("unsupported expression in the model arguments: " + ast.dump(node))


def parse_constructor(call_text):
    """'AsymmetricCroCo3DStereo(a=1, ...)' -> (class name, {arg: value})."""
    tree = ast.parse(call_text.strip(), mode="eval")
    call = tree.body
    if not isinstance(call, ast.Call) or not isinstance(call.func, ast.Name):
        raise ValueError("the model arguments are not a constructor call: " + call_text)
    if call.args:
        raise ValueError("positional constructor arguments are not supported")
    args = {kw.arg: literal(kw.value) for kw in call.keywords}
    return call.func.id, args


def official_args(args):
    """What dust3r.model.load_model does to the arguments before building."""
    args = dict(args)
    if args.get("patch_embed_cls") == "ManyAR_PatchEmbed":
        args["patch_embed_cls"] = "PatchEmbedDust3R"
    args["landscape_only"] = False
    unknown = sorted(set(args) - KNOWN_ARGS)
    if unknown:
        raise ValueError("constructor arguments fleetcal does not know: " + ", ".join(unknown))
    return args


def fix_state_dict(state):
    state = {k[len("module."):] if k.startswith("module.") else k: v for k, v in state.items()}
    if not any(k.startswith("dec_blocks2.") for k in state):
        for k, v in list(state.items()):
            if k.startswith("dec_blocks."):
                state["dec_blocks2." + k[len("dec_blocks."):]] = v
    return state


def write_safetensors(path, tensors, metadata):
    header = {"__metadata__": metadata}
    blobs = []
    offset = 0
    for name, t in tensors:
        t = t.detach().cpu().contiguous()
        if t.dtype not in DTYPES:
            raise ValueError("tensor %s has unsupported dtype %s" % (name, t.dtype))
        data = t.numpy().tobytes() if t.dtype != torch.bfloat16 else \
            t.view(torch.int16).numpy().tobytes()
        header[name] = {"dtype": DTYPES[t.dtype], "shape": list(t.shape),
                        "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    raw = json.dumps(header, separators=(",", ":")).encode("utf-8")
    raw += b" " * ((8 - len(raw) % 8) % 8)  # keep the data 8-byte aligned
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        f.write(struct.pack("<Q", len(raw)))
        f.write(raw)
        for b in blobs:
            f.write(b)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def convert(pth, out, config_out=None, model_args=None, dtype="float32"):
    ckpt = torch.load(pth, map_location="cpu")
    if isinstance(ckpt, dict) and "model" in ckpt and isinstance(ckpt["model"], dict):
        state = ckpt["model"]
    elif isinstance(ckpt, dict) and all(isinstance(v, torch.Tensor) for v in ckpt.values()):
        state = ckpt
    else:
        raise ValueError(pth + ": expected {'model': state_dict, 'args': ...} or a state_dict")
    if model_args is None:
        args = ckpt.get("args") if isinstance(ckpt, dict) else None
        model_args = getattr(args, "model", None) if args is not None else None
        if model_args is None and isinstance(args, dict):
            model_args = args.get("model")
    if model_args is None:
        raise ValueError(pth + ": no args.model in the checkpoint; pass --model-args")
    cls, cargs = parse_constructor(model_args)
    if cls != "AsymmetricCroCo3DStereo":
        raise ValueError("unsupported model class " + cls)
    cargs = official_args(cargs)
    config = {"constructor": "dust3r.model.AsymmetricCroCo3DStereo", "constructor_args": cargs,
              "source": os.path.basename(pth), "source_args": model_args}
    config_text = json.dumps(config, indent=1)  # writes inf as Infinity, as the reference files

    state = fix_state_dict(state)
    target = {"float32": torch.float32, "float16": torch.float16, "keep": None}[dtype]
    tensors = []
    for name, t in state.items():
        if not isinstance(t, torch.Tensor):
            raise ValueError("state_dict entry %s is not a tensor" % name)
        if target is not None and t.is_floating_point():
            t = t.to(target)
        tensors.append((name, t))
    write_safetensors(out, tensors, {"format": "pt", "dust3r_config": config_text,
                                     "source": os.path.basename(pth)})
    if config_out is None:
        config_out = os.path.splitext(out)[0] + ".json"
    with open(config_out, "w") as f:
        f.write(config_text + "\n")
    return len(tensors), config_out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("pth", help="official checkpoint (.pth)")
    p.add_argument("out", help="output weights (.safetensors)")
    p.add_argument("--config", help="output config JSON (default: OUT without .safetensors + .json)")
    p.add_argument("--model-args", help="constructor call when the checkpoint has no args.model")
    p.add_argument("--dtype", default="float32", choices=["float32", "float16", "keep"])
    a = p.parse_args(argv)
    try:
        n, cfg = convert(a.pth, a.out, a.config, a.model_args, a.dtype)
    except Exception as e:  # noqa: BLE001 - any failure is reported, never a traceback
        print("convert_checkpoint: " + str(e), file=sys.stderr)
        return 2
    print("convert_checkpoint: %d tensors -> %s, config -> %s" % (n, a.out, cfg))
    return 0


if __name__ == "__main__":
    sys.exit(main())
