"""A full-size CLIP ViT-B/32 with RANDOM weights, traced to TorchScript the way OpenAI's
ViT-B-32.pt is (torch.jit.trace_module with forward, encode_image and encode_text), for
timing only (tools/bench-clip). Its embeddings mean nothing; no CLIP figure may come
from it. Written from the architecture in the CLIP paper (Radford et al. 2021, sec. 2.4):

  image: 32x32 patches of a 224 px image -> width 768, 12 pre-LN transformer layers
         (12 heads), class token, LayerNorm, projection to 512
  text:  49408-token vocabulary, context 77, width 512, 12 causal layers (8 heads),
         the end token's (largest id's) feature, LayerNorm, projection to 512

  /usr/bin/python3 tools/bench_clip_model.py OUT.pt
"""
import os
import sys
import tempfile

import torch
from torch import nn


class QuickGELU(nn.Module):
    def forward(self, x):
        return x * torch.sigmoid(1.702 * x)


class Block(nn.Module):
    def __init__(self, width, heads, causal_len=None):
        super().__init__()
        self.ln_1 = nn.LayerNorm(width)
        self.attn = nn.MultiheadAttention(width, heads)
        self.ln_2 = nn.LayerNorm(width)
        self.mlp = nn.Sequential(nn.Linear(width, 4 * width), QuickGELU(),
                                 nn.Linear(4 * width, width))
        mask = None
        if causal_len:
            mask = torch.full((causal_len, causal_len), float("-inf")).triu_(1)
        self.register_buffer("mask", mask, persistent=False)

    def forward(self, x):  # x: [sequence, batch, width]
        h = self.ln_1(x)
        x = x + self.attn(h, h, h, need_weights=False, attn_mask=self.mask)[0]
        return x + self.mlp(self.ln_2(x))


class Vision(nn.Module):
    def __init__(self, side=224, patch=32, width=768, layers=12, heads=12, embed=512):
        super().__init__()
        scale = width ** -0.5
        self.conv1 = nn.Conv2d(3, width, kernel_size=patch, stride=patch, bias=False)
        self.class_embedding = nn.Parameter(scale * torch.randn(width))
        self.positional_embedding = nn.Parameter(scale * torch.randn((side // patch) ** 2 + 1, width))
        self.ln_pre = nn.LayerNorm(width)
        self.blocks = nn.Sequential(*[Block(width, heads) for _ in range(layers)])
        self.ln_post = nn.LayerNorm(width)
        self.proj = nn.Parameter(scale * torch.randn(width, embed))

    def forward(self, image):
        x = self.conv1(image).flatten(2).permute(0, 2, 1)  # [B, 49, width]
        cls = self.class_embedding.expand(x.shape[0], 1, -1)
        x = self.ln_pre(torch.cat([cls, x], 1) + self.positional_embedding)
        x = self.blocks(x.permute(1, 0, 2)).permute(1, 0, 2)
        return self.ln_post(x[:, 0, :]) @ self.proj


class Clip(nn.Module):
    def __init__(self, vocab=49408, context=77, width=512, layers=12, heads=8, embed=512):
        super().__init__()
        torch.manual_seed(0)
        self.visual = Vision(embed=embed)
        self.token_embedding = nn.Embedding(vocab, width)
        self.positional_embedding = nn.Parameter(0.01 * torch.randn(context, width))
        self.blocks = nn.Sequential(*[Block(width, heads, context) for _ in range(layers)])
        self.ln_final = nn.LayerNorm(width)
        self.text_projection = nn.Parameter(width ** -0.5 * torch.randn(width, embed))
        self.logit_scale = nn.Parameter(torch.tensor(4.6052))

    def encode_image(self, image):
        return self.visual(image)

    def encode_text(self, text):
        x = self.token_embedding(text) + self.positional_embedding
        x = self.ln_final(self.blocks(x.permute(1, 0, 2)).permute(1, 0, 2))
        return x[torch.arange(x.shape[0]), text.argmax(dim=-1)] @ self.text_projection

    def forward(self, image, text):
        i = self.encode_image(image)
        t = self.encode_text(text)
        i = i / i.norm(dim=1, keepdim=True)
        t = t / t.norm(dim=1, keepdim=True)
        return self.logit_scale.exp() * i @ t.t()


def main():
    out = sys.argv[1]
    model = Clip().eval()
    image = torch.randn(1, 3, 224, 224)
    text = torch.zeros(1, 77, dtype=torch.long)
    text[0, :3] = torch.tensor([49406, 320, 49407])
    with torch.no_grad():
        traced = torch.jit.trace_module(model, {"forward": (image, text),
                                                "encode_image": (image,),
                                                "encode_text": (text,)})
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(out) or ".", suffix=".tmp")
    os.close(fd)
    try:
        traced.save(tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, out)
    except BaseException:
        os.unlink(tmp)
        raise


if __name__ == "__main__":
    main()
