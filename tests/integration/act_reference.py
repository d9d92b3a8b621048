#!/usr/bin/python3
"""ACT in PyTorch eager, written independently from LeRobot's modeling_act.py structure (names,
post-norm layers, the 2-D sinusoid as LeRobot computes it, FrozenBatchNorm2d), to check that a
checkpoint our C++ writes means the same thing to a PyTorch implementation, and to time the same
architecture in PyTorch for the latency benchmark.

  act_reference.py predict CHECKPOINT_DIR [--avaloha]  -> JSON chunk for the fixed test inputs,
      the checkpoint loaded as LeRobot loads one ({"refused": why} and exit 3 where LeRobot would
      refuse it); --avaloha takes the backbone width from avaloha.json
  act_reference.py write-lerobot DIR [SEED]   -> a checkpoint in LeRobot's layout (random weights)
  act_reference.py bench --cameras N --height H --width W [--iters K]  -> JSON timing
Needs python3-torch (Debian) and numpy; no LeRobot, no torchvision.
"""
import json
import math
import os
import struct
import sys
import time

import numpy as np
import torch
from torch import nn


def load_safetensors(path):
    data = open(path, "rb").read()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + n])
    base = 8 + n
    out = {}
    for name, v in header.items():
        if name == "__metadata__":
            continue
        s, e = v["data_offsets"]
        # LeRobot's loader casts every statistic to float32 (count is stored as I64 by some).
        np_type = {"F32": "<f4", "F64": "<f8", "I64": "<i8"}[v["dtype"]]
        arr = np.frombuffer(data[base + s : base + e], dtype=np_type).astype("<f4")
        out[name] = torch.from_numpy(arr).reshape(v["shape"])
    return out


class FrozenBatchNorm2d(nn.Module):
    def __init__(self, n):
        super().__init__()
        self.register_buffer("weight", torch.ones(n))
        self.register_buffer("bias", torch.zeros(n))
        self.register_buffer("running_mean", torch.zeros(n))
        self.register_buffer("running_var", torch.ones(n))

    def forward(self, x):
        scale = self.weight * (self.running_var + 1e-5).rsqrt()
        bias = self.bias - self.running_mean * scale
        return x * scale[None, :, None, None] + bias[None, :, None, None]


class BasicBlock(nn.Module):
    def __init__(self, cin, cout, stride):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = FrozenBatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = FrozenBatchNorm2d(cout)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(
                nn.Conv2d(cin, cout, 1, stride, bias=False), FrozenBatchNorm2d(cout)
            )

    def forward(self, x):
        idt = x if self.downsample is None else self.downsample(x)
        y = torch.relu(self.bn1(self.conv1(x)))
        return torch.relu(self.bn2(self.conv2(y)) + idt)


class ResNet18(nn.Module):
    def __init__(self, w):
        super().__init__()
        self.conv1 = nn.Conv2d(3, w, 7, 2, 3, bias=False)
        self.bn1 = FrozenBatchNorm2d(w)
        self.layer1 = nn.Sequential(BasicBlock(w, w, 1), BasicBlock(w, w, 1))
        self.layer2 = nn.Sequential(BasicBlock(w, 2 * w, 2), BasicBlock(2 * w, 2 * w, 1))
        self.layer3 = nn.Sequential(BasicBlock(2 * w, 4 * w, 2), BasicBlock(4 * w, 4 * w, 1))
        self.layer4 = nn.Sequential(BasicBlock(4 * w, 8 * w, 2), BasicBlock(8 * w, 8 * w, 1))

    def forward(self, x):
        x = torch.relu(self.bn1(self.conv1(x)))
        x = nn.functional.max_pool2d(x, 3, 2, 1)
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))


class EncoderLayer(nn.Module):
    def __init__(self, d, heads, ff):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d, heads, dropout=0.1)
        self.linear1 = nn.Linear(d, ff)
        self.dropout = nn.Dropout(0.1)
        self.linear2 = nn.Linear(ff, d)
        self.norm1 = nn.LayerNorm(d)
        self.norm2 = nn.LayerNorm(d)
        self.dropout1 = nn.Dropout(0.1)
        self.dropout2 = nn.Dropout(0.1)

    def forward(self, x, pos):
        skip = x
        q = k = x + pos
        x = self.self_attn(q, k, value=x)[0]
        x = self.norm1(skip + self.dropout1(x))
        skip = x
        x = self.linear2(self.dropout(torch.relu(self.linear1(x))))
        return self.norm2(skip + self.dropout2(x))


class DecoderLayer(nn.Module):
    def __init__(self, d, heads, ff):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d, heads, dropout=0.1)
        self.multihead_attn = nn.MultiheadAttention(d, heads, dropout=0.1)
        self.linear1 = nn.Linear(d, ff)
        self.dropout = nn.Dropout(0.1)
        self.linear2 = nn.Linear(ff, d)
        self.norm1 = nn.LayerNorm(d)
        self.norm2 = nn.LayerNorm(d)
        self.norm3 = nn.LayerNorm(d)
        self.dropout1 = nn.Dropout(0.1)
        self.dropout2 = nn.Dropout(0.1)
        self.dropout3 = nn.Dropout(0.1)

    def forward(self, x, mem, mem_pos, qpos):
        skip = x
        q = k = x + qpos
        x = self.norm1(skip + self.dropout1(self.self_attn(q, k, value=x)[0]))
        skip = x
        x = self.multihead_attn(query=x + qpos, key=mem + mem_pos, value=mem)[0]
        x = self.norm2(skip + self.dropout2(x))
        skip = x
        x = self.linear2(self.dropout(torch.relu(self.linear1(x))))
        return self.norm3(skip + self.dropout3(x))


class Encoder(nn.Module):
    def __init__(self, n, d, heads, ff):
        super().__init__()
        self.layers = nn.ModuleList([EncoderLayer(d, heads, ff) for _ in range(n)])

    def forward(self, x, pos):
        for layer in self.layers:
            x = layer(x, pos)
        return x


class Decoder(nn.Module):
    def __init__(self, n, d, heads, ff):
        super().__init__()
        self.layers = nn.ModuleList([DecoderLayer(d, heads, ff) for _ in range(n)])
        self.norm = nn.LayerNorm(d)

    def forward(self, x, mem, mem_pos, qpos):
        for layer in self.layers:
            x = layer(x, mem, mem_pos, qpos)
        return self.norm(x)


def sinusoid_2d(x, dim):
    """LeRobot's ACTSinusoidalPositionEmbedding2d, dimension = dim_model // 2."""
    eps, two_pi = 1e-6, 2 * math.pi
    not_mask = torch.ones_like(x[0, :1])
    y_range = not_mask.cumsum(1, dtype=torch.float32)
    x_range = not_mask.cumsum(2, dtype=torch.float32)
    y_range = y_range / (y_range[:, -1:, :] + eps) * two_pi
    x_range = x_range / (x_range[:, :, -1:] + eps) * two_pi
    inv = 10000 ** (2 * (torch.arange(dim, dtype=torch.float32) // 2) / dim)
    px = x_range.unsqueeze(-1) / inv
    py = y_range.unsqueeze(-1) / inv
    px = torch.stack((px[..., 0::2].sin(), px[..., 1::2].cos()), dim=-1).flatten(3)
    py = torch.stack((py[..., 0::2].sin(), py[..., 1::2].cos()), dim=-1).flatten(3)
    return torch.cat((py, px), dim=3).permute(0, 3, 1, 2)


class ACT(nn.Module):
    def __init__(self, cfg, width):
        super().__init__()
        d, h, ff = cfg["dim_model"], cfg["n_heads"], cfg["dim_feedforward"]
        state = cfg["input_features"]["observation.state"]["shape"][0]
        action = cfg["output_features"]["action"]["shape"][0]
        chunk, latent = cfg["chunk_size"], cfg["latent_dim"]
        self.cfg, self.latent = cfg, latent
        self.backbone = ResNet18(width)
        self.vae_encoder = Encoder(cfg["n_vae_encoder_layers"], d, h, ff)
        self.vae_encoder_cls_embed = nn.Embedding(1, d)
        self.vae_encoder_robot_state_input_proj = nn.Linear(state, d)
        self.vae_encoder_action_input_proj = nn.Linear(action, d)
        self.vae_encoder_latent_output_proj = nn.Linear(d, 2 * latent)
        self.register_buffer("vae_encoder_pos_enc", torch.zeros(1, chunk + 2, d))
        self.encoder = Encoder(cfg["n_encoder_layers"], d, h, ff)
        self.decoder = Decoder(cfg["n_decoder_layers"], d, h, ff)
        self.encoder_robot_state_input_proj = nn.Linear(state, d)
        self.encoder_latent_input_proj = nn.Linear(latent, d)
        self.encoder_img_feat_input_proj = nn.Conv2d(8 * width, d, 1)
        self.encoder_1d_feature_pos_embed = nn.Embedding(2, d)
        self.decoder_pos_embed = nn.Embedding(chunk, d)
        self.action_head = nn.Linear(d, action)

    def forward(self, state, images):
        b = state.shape[0]
        z = torch.zeros(b, self.latent)
        tokens = [self.encoder_latent_input_proj(z), self.encoder_robot_state_input_proj(state)]
        pos = list(self.encoder_1d_feature_pos_embed.weight.unsqueeze(1))
        tokens = [t for t in tokens]
        for img in images:
            f = self.backbone(img)
            p = sinusoid_2d(f, self.cfg["dim_model"] // 2).to(dtype=f.dtype)
            f = self.encoder_img_feat_input_proj(f)
            f = f.flatten(2).permute(2, 0, 1)  # (h w) b c
            p = p.flatten(2).permute(2, 0, 1)
            tokens.extend(list(f))
            pos.extend(list(p))
        x = torch.stack(tokens, 0)
        p = torch.stack(pos, 0)
        mem = self.encoder(x, p)
        dec = torch.zeros(self.cfg["chunk_size"], b, self.cfg["dim_model"])
        out = self.decoder(dec, mem, p, self.decoder_pos_embed.weight.unsqueeze(1))
        return self.action_head(out.transpose(0, 1))


def camera_keys(cfg):
    """LeRobot's image features: every VISUAL input, in config order (observation.images.* or the
    single-camera observation.image)."""
    return [k for k, f in cfg["input_features"].items()
            if f.get("type") == "VISUAL" or k.startswith("observation.images.")]


def test_inputs(cfg):
    """The fixed inputs the C++ test builds the same way."""
    state_dim = cfg["input_features"]["observation.state"]["shape"][0]
    state = [math.sin(0.3 + k) for k in range(state_dim)]
    images = []
    cams = camera_keys(cfg)
    for ci, _ in enumerate(cams):
        _, h, w = cfg["input_features"][cams[ci]]["shape"]
        y, x = np.mgrid[0:h, 0:w]
        img = np.stack([(x * 7 + y * 13 + c * 50 + ci * 30) % 256 for c in range(3)], 0)
        images.append(img.astype(np.uint8))
    return cams, state, images


class Refused(Exception):
    pass


def pipeline_state(ckpt, json_name, registry_name):
    """The state file and eps of a pipeline's (un)normaliser step, found as LeRobot's
    DataProcessorPipeline.from_pretrained finds it: by the step's "state_file" in the JSON."""
    path = os.path.join(ckpt, json_name)
    if not os.path.exists(path):
        raise Refused(f"{json_name} is missing: make_pre_post_processors has no pipeline to read")
    pipe = json.load(open(path))
    for step in pipe["steps"]:
        if step.get("registry_name") == registry_name:
            stats = load_safetensors(os.path.join(ckpt, step["state_file"]))
            return stats, step.get("config", {}).get("eps", 1e-8)
    raise Refused(f"{json_name} has no {registry_name} step")


def predict(ckpt, avaloha_width=False):
    """The chunk for the fixed inputs, loaded as LeRobot loads a pretrained ACT: config.json must
    be "type": "act", the backbone is torchvision's ResNet-18 (width 64; LeRobot reads no other
    file), every tensor must match (strict), statistics come through the two pipelines. With
    avaloha_width, avaloha.json's backbone width is taken (to check the maths of narrow models)."""
    cfg = json.load(open(os.path.join(ckpt, "config.json")))
    width = 64
    if avaloha_width:
        width = json.load(open(os.path.join(ckpt, "avaloha.json")))["backbone_width"]
    elif cfg.get("type") != "act":
        raise Refused(f"config.json: Couldn't find a choice class for '{cfg.get('type')}' "
                      "(LeRobot knows act, diffusion, ...)")
    model = ACT(cfg, width).eval()
    sd = {k[len("model.") :]: v for k, v in load_safetensors(os.path.join(ckpt, "model.safetensors")).items()}
    missing, unexpected = model.load_state_dict(sd, strict=False)
    bad = [(k, tuple(v.shape), tuple(model.state_dict()[k].shape)) for k, v in sd.items()
           if k in model.state_dict() and model.state_dict()[k].shape != v.shape]
    if missing or unexpected or bad:
        raise Refused(f"load_state_dict: {len(missing)} missing, {len(unexpected)} unexpected, "
                      f"{len(bad)} size mismatches (first: {bad[:1]})")
    norm, eps = pipeline_state(ckpt, "policy_preprocessor.json", "normalizer_processor")
    post, _ = pipeline_state(ckpt, "policy_postprocessor.json", "unnormalizer_processor")
    cams, state, images = test_inputs(cfg)
    st = (torch.tensor([state]) - norm["observation.state.mean"]) / (norm["observation.state.std"] + eps)
    imgs = []
    for cam, img in zip(cams, images):
        t = torch.from_numpy(img).float().div(255.0).unsqueeze(0)
        imgs.append((t - norm[cam + ".mean"]) / (norm[cam + ".std"] + eps))
    with torch.no_grad():
        a = model(st, imgs)[0]
    a = a * post["action.std"] + post["action.mean"]
    return a.flatten().tolist()


def save_safetensors(path, tensors):
    """safetensors as the Rust writer lays it out: header padded with spaces to 8 bytes."""
    header, blobs, offset = {}, [], 0
    for name in sorted(tensors):
        t = tensors[name].contiguous()
        dtype = {torch.float32: "F32", torch.int64: "I64"}[t.dtype]
        raw = t.numpy().tobytes()
        header[name] = {"dtype": dtype, "shape": list(t.shape), "data_offsets": [offset, offset + len(raw)]}
        blobs.append(raw)
        offset += len(raw)
    header["__metadata__"] = {"format": "pt"}
    h = json.dumps(header).encode()
    h += b" " * ((8 - len(h) % 8) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(h)) + h + b"".join(blobs))


def write_lerobot(ckpt, seed):
    """A checkpoint in the layout LeRobot writes, with what a C++ loader can get wrong: an int for
    an int-typed flag, the single-camera observation.image key, a preprocessor whose normaliser is
    at step 4 (an audio step before it), action statistics that differ between the pre- and
    postprocessor, every statistic LeRobot computes (min, max, count as I64, quantiles)."""
    os.makedirs(ckpt, exist_ok=True)
    torch.manual_seed(seed)
    d, state_dim, action_dim, chunk, h, w = 64, 14, 14, 10, 64, 96
    feats = {"observation.state": {"type": "STATE", "shape": [state_dim]},
             "observation.image": {"type": "VISUAL", "shape": [3, h, w]}}
    out = {"action": {"type": "ACTION", "shape": [action_dim]}}
    cfg = {"type": "act", "n_obs_steps": 1, "input_features": feats, "output_features": out,
           "device": "cpu", "use_amp": False, "push_to_hub": False, "repo_id": None,
           "normalization_mapping": {"VISUAL": "MEAN_STD", "STATE": "MEAN_STD", "ACTION": "MEAN_STD"},
           "chunk_size": chunk, "n_action_steps": chunk, "vision_backbone": "resnet18",
           "pretrained_backbone_weights": None, "replace_final_stride_with_dilation": 0,
           "pre_norm": False, "dim_model": d, "n_heads": 4, "dim_feedforward": 128,
           "feedforward_activation": "relu", "n_encoder_layers": 2, "n_decoder_layers": 1,
           "use_vae": True, "latent_dim": 32, "n_vae_encoder_layers": 1,
           "temporal_ensemble_coeff": None, "dropout": 0.1, "kl_weight": 10.0,
           "optimizer_lr": 1e-05, "optimizer_weight_decay": 0.0001, "optimizer_lr_backbone": 1e-05}
    json.dump(cfg, open(os.path.join(ckpt, "config.json"), "w"), indent=4)
    model = ACT(cfg, 64)
    with torch.no_grad():
        for name, p in model.named_parameters():
            p.copy_(torch.randn_like(p) * (0.5 / math.sqrt(max(1, p[0].numel()))) if p.dim() > 1
                    else torch.randn_like(p) * 0.1)
        for name, b in model.named_buffers():
            if name.endswith("running_var"):
                b.copy_(torch.rand_like(b) + 0.5)
            elif name.endswith("running_mean"):
                b.copy_(torch.randn_like(b) * 0.1)
            elif name.endswith(".weight") or name.endswith(".bias"):  # frozen batch norm
                b.copy_(torch.randn_like(b) * 0.1 + (1.0 if name.endswith(".weight") else 0.0))
    save_safetensors(os.path.join(ckpt, "model.safetensors"),
                     {"model." + k: v for k, v in model.state_dict().items()})
    k = torch.arange(state_dim, dtype=torch.float32)
    stats = {
        "observation.state.mean": 0.1 * k - 0.3, "observation.state.std": 0.4 + 0.02 * k,
        "observation.state.min": 0.1 * k - 1.3, "observation.state.max": 0.1 * k + 0.7,
        "observation.state.count": torch.tensor([1234], dtype=torch.int64),
        "observation.state.q01": 0.1 * k - 1.2, "observation.state.q99": 0.1 * k + 0.6,
        "action.mean": -0.05 * k, "action.std": 0.8 + 0.01 * k,
        "action.min": -0.05 * k - 2, "action.max": -0.05 * k + 2,
        "action.count": torch.tensor([1234], dtype=torch.int64),
        "observation.image.mean": torch.tensor([0.5, 0.45, 0.4]).view(3, 1, 1),
        "observation.image.std": torch.tensor([0.2, 0.25, 0.3]).view(3, 1, 1),
        "observation.image.min": torch.zeros(3, 1, 1), "observation.image.max": torch.ones(3, 1, 1),
        "observation.image.count": torch.tensor([1234], dtype=torch.int64),
    }
    post_stats = dict(stats)
    post_stats["action.mean"] = stats["action.mean"] + 0.05  # the unnormaliser's win
    pre_file = "policy_preprocessor_step_4_normalizer_processor.safetensors"
    post_file = "policy_postprocessor_step_0_unnormalizer_processor.safetensors"
    save_safetensors(os.path.join(ckpt, pre_file), stats)
    save_safetensors(os.path.join(ckpt, post_file), post_stats)
    norm_map = cfg["normalization_mapping"]
    device = {"registry_name": "device_processor", "config": {"device": "cpu", "float_dtype": None}}
    pre = {"name": "policy_preprocessor", "steps": [
        {"registry_name": "rename_observations_processor", "config": {"rename_map": {}}},
        {"registry_name": "to_batch_processor", "config": {}},
        device,
        {"registry_name": "audio_processor", "config": {}},
        {"registry_name": "normalizer_processor",
         "config": {"eps": 1e-08, "features": {**feats, **out}, "norm_map": norm_map},
         "state_file": pre_file}]}
    post = {"name": "policy_postprocessor", "steps": [
        {"registry_name": "unnormalizer_processor",
         "config": {"eps": 1e-08, "features": out, "norm_map": norm_map}, "state_file": post_file},
        device]}
    json.dump(pre, open(os.path.join(ckpt, "policy_preprocessor.json"), "w"), indent=2)
    json.dump(post, open(os.path.join(ckpt, "policy_postprocessor.json"), "w"), indent=2)


def bench(cameras, height, width, iters):
    torch.set_num_threads(2)
    cfg = {"dim_model": 512, "n_heads": 8, "dim_feedforward": 3200, "chunk_size": 50,
           "latent_dim": 32, "n_encoder_layers": 4, "n_decoder_layers": 1, "n_vae_encoder_layers": 4,
           "input_features": {"observation.state": {"shape": [21]}},
           "output_features": {"action": {"shape": [21]}}}
    torch.manual_seed(0)
    model = ACT(cfg, 64).eval()
    state = torch.zeros(1, 21)
    imgs = [torch.rand(1, 3, height, width) for _ in range(cameras)]
    times = []
    with torch.no_grad():
        model(state, imgs)  # warm-up
        for _ in range(iters):
            t0 = time.perf_counter()
            model(state, imgs)
            times.append(time.perf_counter() - t0)
    times.sort()
    return {"cameras": cameras, "height": height, "width": width, "iters": iters,
            "ms_p50": 1e3 * times[len(times) // 2], "ms_min": 1e3 * times[0],
            "torch": torch.__version__, "threads": torch.get_num_threads()}


if __name__ == "__main__":
    try:
        if len(sys.argv) >= 3 and sys.argv[1] == "predict":
            avaloha = "--avaloha" in sys.argv[2:]
            ckpt = [a for a in sys.argv[2:] if a != "--avaloha"][0]
            print(json.dumps(predict(ckpt, avaloha)))
        elif len(sys.argv) >= 3 and sys.argv[1] == "write-lerobot":
            write_lerobot(sys.argv[2], int(sys.argv[3]) if len(sys.argv) > 3 else 0)
            print(json.dumps({"written": sys.argv[2]}))
        elif len(sys.argv) >= 2 and sys.argv[1] == "bench":
            args = dict(zip(sys.argv[2::2], sys.argv[3::2]))
            print(json.dumps(bench(int(args.get("--cameras", 1)), int(args.get("--height", 240)),
                                   int(args.get("--width", 320)), int(args.get("--iters", 5)))))
        else:
            print(__doc__)
            sys.exit(2)
    except Refused as e:
        print(json.dumps({"refused": str(e)}))
        sys.exit(3)
