"""Small CPU-real-time networks for the contracts in CONTRACT.md.

All take `rgb / 255` (plus Delta for RGB-Delta) and normalise inside.
Upsampling is ConvTranspose only (k4 s2 p1 doubles; k3 s2 p1 maps 8 -> 15
rows, which is what 120-row inputs need at stride 8).
"""
import math

import torch
import torch.nn as nn
import torch.nn.functional as F

import det


def conv_bn(cin, cout, k=3, s=1, groups=1, act=True):
    layers = [nn.Conv2d(cin, cout, k, s, k // 2, groups=groups, bias=False), nn.BatchNorm2d(cout)]
    if act:
        layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


class DWSep(nn.Module):
    """MobileNet depthwise-separable block (dw3x3-BN-ReLU, pw1x1-BN-ReLU), residual when shapes match."""

    def __init__(self, cin, cout, stride=1):
        super().__init__()
        self.dw = conv_bn(cin, cin, 3, stride, groups=cin)
        self.pw = conv_bn(cin, cout, 1, 1)
        self.res = stride == 1 and cin == cout

    def forward(self, x):
        y = self.pw(self.dw(x))
        return x + y if self.res else y


def up(cin, cout, rows_out_odd=False):
    """ConvTranspose x2; rows_out_odd: 8 -> 15 rows (k3 s2 p1) instead of 2x (k4 s2 p1).

    Width always doubles, so the odd-row case uses kernel (3, 4), padding 1.
    """
    if rows_out_odd:
        return nn.Sequential(nn.ConvTranspose2d(cin, cout, (3, 4), 2, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))
    return nn.Sequential(nn.ConvTranspose2d(cin, cout, 4, 2, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class Normalize(nn.Module):
    def __init__(self, channels):
        super().__init__()
        mean = [0.5] * channels
        std = [0.25] * channels
        if channels == 4:
            mean[3], std[3] = 0.0, 0.05  # Delta is mostly small
        self.register_buffer("mean", torch.tensor(mean).view(1, -1, 1, 1))
        self.register_buffer("inv_std", 1.0 / torch.tensor(std).view(1, -1, 1, 1))

    def forward(self, x):
        return (x - self.mean) * self.inv_std


class Encoder(nn.Module):
    """Feature pyramid at strides 2, 4, 8, 16, 32 (60x80, 30x40, 15x20, 8x10, 4x5 for 120x160)."""

    def __init__(self, cin=3, widths=(16, 24, 48, 64, 96), blocks=(0, 1, 2, 2, 2)):
        super().__init__()
        self.norm = Normalize(cin)
        self.stem = conv_bn(cin, widths[0], 3, 2)
        stages = []
        prev = widths[0]
        for i, (w, n) in enumerate(zip(widths, blocks)):
            layers = []
            if i > 0:
                layers.append(DWSep(prev, w, 2))
            for _ in range(n):
                layers.append(DWSep(w, w, 1))
            stages.append(nn.Sequential(*layers))
            prev = w
        self.stages = nn.ModuleList(stages)
        self.widths = widths

    def forward(self, x):
        x = self.stem(self.norm(x))
        feats = []
        for st in self.stages:
            x = st(x)
            feats.append(x)
        return feats  # strides 2, 4, 8, 16, 32


class Segmenter(nn.Module):
    """FCN8-like: stride-32 context upsampled by ConvTranspose and fused (added) with
    projected stride-16 and stride-8 features (skip=True), then upsampled x8 to full size.
    skip=False: same layers minus the two skip projections (FCN32-like).
    fine_skips=True (with skip): also the stride-4 and stride-2 features, projected and
    added after the x2 upsamplings to those strides (FCN2-like), so that structures a few
    pixels wide (chair legs) reach the output. `zero_fine_skips()` makes the two new
    projections output zero: the network then computes exactly the FCN8-like one."""

    def __init__(self, skip=True, widths=(16, 24, 48, 64, 96), num_classes=3, fine_skips=False):
        super().__init__()
        if fine_skips and not skip:
            raise ValueError("fine_skips needs skip")
        self.skip = skip
        self.fine_skips = fine_skips
        self.enc = Encoder(3, widths)
        w = widths
        self.up32 = up(w[4], w[3])            # 4x5 -> 8x10
        self.dec16 = DWSep(w[3], w[3])
        self.up16 = up(w[3], w[2], True)      # 8x10 -> 15x20
        self.dec8 = DWSep(w[2], w[2])
        if skip:
            self.skip16 = conv_bn(w[3], w[3], 1, act=False)
            self.skip8 = conv_bn(w[2], w[2], 1, act=False)
        self.up8 = up(w[2], 24)               # 15x20 -> 30x40
        self.dec4 = DWSep(24, 24)
        self.up4 = up(24, 16)                 # -> 60x80
        if fine_skips:
            self.skip4 = conv_bn(w[1], 24, 1, act=False)
            self.skip2 = conv_bn(w[0], 16, 1, act=False)
        self.head = nn.ConvTranspose2d(16, num_classes, 4, 2, 1)  # -> 120x160

    def zero_fine_skips(self):
        with torch.no_grad():
            for s in (self.skip4, self.skip2):
                conv, bn = s[0], s[1]
                conv.weight.zero_()
                bn.weight.fill_(1.0)
                bn.bias.zero_()
                bn.running_mean.zero_()
                bn.running_var.fill_(1.0 - bn.eps)

    def forward(self, x):
        f = self.enc(x)
        y = self.up32(f[4])
        if self.skip:
            y = y + self.skip16(f[3])
        y = self.dec16(y)
        y = self.up16(y)
        if self.skip:
            y = y + self.skip8(f[2])
        y = self.dec8(y)
        y = self.up8(y)
        if self.fine_skips:
            y = y + self.skip4(f[1])
        y = self.up4(self.dec4(y))
        if self.fine_skips:
            y = y + self.skip2(f[0])
        return self.head(y)


class DepthNet(nn.Module):
    """U-Net-style depth regressor; in_ch 3 (RGB) or 4 (RGB-Delta), otherwise identical.
    Output metres = exp(clamped log-depth)."""

    def __init__(self, in_ch=3, widths=(16, 24, 48, 64, 96)):
        super().__init__()
        w = widths
        self.enc = Encoder(in_ch, w)
        self.up32 = up(w[4], w[3])
        self.dec16 = nn.Sequential(DWSep(w[3], w[3]), DWSep(w[3], w[3]))
        self.up16 = up(w[3], w[2], True)
        self.dec8 = nn.Sequential(DWSep(w[2], w[2]), DWSep(w[2], w[2]))
        self.up8 = up(w[2], w[1])
        self.dec4 = DWSep(w[1], w[1])
        self.up4 = up(w[1], w[0])
        self.dec2 = DWSep(w[0], w[0])
        self.skip16 = conv_bn(w[3], w[3], 1, act=False)
        self.skip8 = conv_bn(w[2], w[2], 1, act=False)
        self.skip4 = conv_bn(w[1], w[1], 1, act=False)
        self.skip2 = conv_bn(w[0], w[0], 1, act=False)
        self.head = nn.ConvTranspose2d(w[0], 1, 4, 2, 1)
        nn.init.constant_(self.head.bias, math.log(2.0))

    def log_depth(self, x):
        f = self.enc(x)
        y = self.dec16(self.up32(f[4]) + self.skip16(f[3]))
        y = self.dec8(self.up16(y) + self.skip8(f[2]))
        y = self.dec4(self.up8(y) + self.skip4(f[1]))
        y = self.dec2(self.up4(y) + self.skip2(f[0]))
        return self.head(y)

    def forward(self, x):
        return torch.exp(torch.clamp(self.log_depth(x), -3.0, 2.5))


class SSD(nn.Module):
    """SSD with a MobileNet-style depthwise-separable backbone and a light top-down
    (FPN-lite) fusion; heads (dw3x3 + 1x1) on the chosen strides.

    anchors: list of {stride, fm_h, fm_w, sizes[, subpixel]}; strides among 4, 8, 16, 32.
    A level with `subpixel` n > 1 has n x n sub-positions per feature cell,
    each with every size (CONTRACT.md): its head's 1x1 convs output n^2 times
    the channels, so small objects get an anchor within a pixel or so of their
    centre for the cost of wider 1x1 head convs only.
    Outputs cls_logits [B, A, C+1] and box_deltas [B, A, 4] in the contract's anchor order.
    """

    LEVEL = {4: 1, 8: 2, 16: 3, 32: 4}

    def __init__(self, num_classes, anchors, widths=(16, 24, 48, 64, 96), blocks=(0, 1, 2, 2, 2),
                 head_ch=None, top_level=4):
        super().__init__()
        self.num_classes = num_classes
        self.anchors = anchors
        self.enc = Encoder(3, widths, blocks)
        head_ch = head_ch or {1: 32, 2: 48, 3: 64, 4: 64}
        used = sorted({self.LEVEL[a["stride"]] for a in anchors})
        lo, hi = used[0], max(used[-1], top_level)
        self.lo, self.hi = lo, hi
        ch = {l: head_ch[l] for l in range(lo, hi + 1)}
        # Lateral 1x1 on every level lo..hi, top-down ConvTranspose x2 between them (FPN-lite).
        self.lat = nn.ModuleDict({str(l): conv_bn(widths[l], ch[l], 1) for l in range(lo, hi + 1)})
        self.td = nn.ModuleDict()
        for l in range(lo, hi):
            # level l+1 -> level l; 15x20 from 8x10 needs the odd-row form.
            self.td[str(l)] = up(ch[l + 1], ch[l], rows_out_odd=(l == 2))
        self.smooth = nn.ModuleDict({str(l): DWSep(ch[l], ch[l]) for l in used})
        self.cls_heads = nn.ModuleList()
        self.box_heads = nn.ModuleList()
        for a in anchors:
            k = len(a["sizes"]) * a.get("subpixel", 1) ** 2
            c = ch[self.LEVEL[a["stride"]]]
            self.cls_heads.append(nn.Sequential(conv_bn(c, c, 3, groups=c), nn.Conv2d(c, k * (num_classes + 1), 1)))
            self.box_heads.append(nn.Sequential(conv_bn(c, c, 3, groups=c), nn.Conv2d(c, k * 4, 1)))
        # Background prior: start with p(background) ~ 0.99.
        for h in self.cls_heads:
            conv = h[-1]
            nn.init.normal_(conv.weight, std=0.01)
            b = torch.zeros(conv.bias.shape)
            b.view(-1, num_classes + 1)[:, 0] = math.log(99.0 * num_classes)
            conv.bias.data.copy_(b)
        for h in self.box_heads:
            nn.init.normal_(h[-1].weight, std=0.01)
            nn.init.zeros_(h[-1].bias)

    def forward(self, x):
        f = self.enc(x)
        lo, hi = self.lo, self.hi
        p = {hi: self.lat[str(hi)](f[hi])}
        for l in range(hi - 1, lo - 1, -1):
            p[l] = self.lat[str(l)](f[l]) + self.td[str(l)](p[l + 1])
        p = {int(l): m(p[int(l)]) for l, m in self.smooth.items()}
        cls, box = [], []
        b = x.shape[0]
        for a, ch, bh in zip(self.anchors, self.cls_heads, self.box_heads):
            fm = p[self.LEVEL[a["stride"]]]
            cls.append(ch(fm).permute(0, 2, 3, 1).reshape(b, -1, self.num_classes + 1))
            box.append(bh(fm).permute(0, 2, 3, 1).reshape(b, -1, 4))
        return torch.cat(cls, 1), torch.cat(box, 1)


def anchor_boxes(anchors):
    """[A, 4] (cx, cy, w, h) in the contract's order (det.anchor_boxes_np)."""
    return torch.tensor(det.anchor_boxes_np(anchors), dtype=torch.float32)


def count_params(m):
    return sum(p.numel() for p in m.parameters())
