#!/usr/bin/python3
"""ACT in PyTorch eager, written independently from LeRobot's modeling_act.py structure (names,
post-norm layers, the 2-D sinusoid as LeRobot computes it, FrozenBatchNorm2d), to check that a
checkpoint our C++ writes means the same thing to a PyTorch implementation, and to time the same
architecture in PyTorch for the latency benchmark.

  act_reference.py predict CHECKPOINT_DIR      -> JSON chunk for the fixed test inputs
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
        assert v["dtype"] == "F32", (name, v["dtype"])
        s, e = v["data_offsets"]
        arr = np.frombuffer(data[base + s : base + e], dtype="<f4").copy()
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


def test_inputs(cfg):
    """The fixed inputs the C++ test builds the same way."""
    state_dim = cfg["input_features"]["observation.state"]["shape"][0]
    state = [math.sin(0.3 + k) for k in range(state_dim)]
    images = []
    cams = [k for k in cfg["input_features"] if k.startswith("observation.images.")]
    for ci, _ in enumerate(cams):
        _, h, w = cfg["input_features"][cams[ci]]["shape"]
        y, x = np.mgrid[0:h, 0:w]
        img = np.stack([(x * 7 + y * 13 + c * 50 + ci * 30) % 256 for c in range(3)], 0)
        images.append(img.astype(np.uint8))
    return cams, state, images


def predict(ckpt):
    cfg = json.load(open(os.path.join(ckpt, "config.json")))
    extra = os.path.join(ckpt, "avaloha.json")
    width = json.load(open(extra))["backbone_width"] if os.path.exists(extra) else 64
    model = ACT(cfg, width).eval()
    sd = {k[len("model.") :]: v for k, v in load_safetensors(os.path.join(ckpt, "model.safetensors")).items()}
    missing, unexpected = model.load_state_dict(sd, strict=False)
    assert not missing and not unexpected, (missing, unexpected)
    norm = load_safetensors(os.path.join(ckpt, "policy_preprocessor_step_3_normalizer_processor.safetensors"))
    post = load_safetensors(os.path.join(ckpt, "policy_postprocessor_step_0_unnormalizer_processor.safetensors"))
    cams, state, images = test_inputs(cfg)
    st = (torch.tensor([state]) - norm["observation.state.mean"]) / (norm["observation.state.std"] + 1e-8)
    imgs = []
    for cam, img in zip(cams, images):
        t = torch.from_numpy(img).float().div(255.0).unsqueeze(0)
        imgs.append((t - norm[cam + ".mean"]) / (norm[cam + ".std"] + 1e-8))
    with torch.no_grad():
        a = model(st, imgs)[0]
    a = a * post["action.std"] + post["action.mean"]
    return a.flatten().tolist()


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
    if len(sys.argv) >= 3 and sys.argv[1] == "predict":
        print(json.dumps(predict(sys.argv[2])))
    elif len(sys.argv) >= 2 and sys.argv[1] == "bench":
        args = dict(zip(sys.argv[2::2], sys.argv[3::2]))
        print(json.dumps(bench(int(args.get("--cameras", 1)), int(args.get("--height", 240)),
                               int(args.get("--width", 320)), int(args.get("--iters", 5)))))
    else:
        print(__doc__)
        sys.exit(2)
