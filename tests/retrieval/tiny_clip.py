"""Test helpers for the CLIP plumbing tests (Debian python3-torch, /usr/bin/python3).

  tiny_clip.py models DIR          DIR/tiny_clip.pt: a TorchScript module with random
                                   weights exposing encode_image(image[B,3,224,224]) and
                                   encode_text(tokens[B,77]) -> [B,512]; NOT CLIP.
                                   DIR/no_methods.pt: a TorchScript module without them.
  tiny_clip.py preprocess W H RGB OUT.f32 [W H RGB OUT.f32 ...]
                                   CLIP's reference preprocessing of raw 8-bit RGB bytes,
                                   written as float32 3x224x224 (see preprocess())
  tiny_clip.py encode MODEL W H RGB TOKENS.i64 OUT.f32
                                   preprocesses the image, runs the model on it and on the
                                   token ids; writes image then text embedding (float32)
Each call imports torch (seconds), so the tests batch their work into few calls.
"""
import os
import sys
import tempfile

import numpy as np
import torch
import torch.nn.functional as F

MEAN = (0.48145466, 0.4578275, 0.40821073)
STD = (0.26862954, 0.26130258, 0.27577711)


class TinyClip(torch.nn.Module):
    def __init__(self):
        super().__init__()
        torch.manual_seed(0)
        self.patch = torch.nn.Conv2d(3, 8, kernel_size=32, stride=32)  # 7 x 7 patches
        self.image_proj = torch.nn.Linear(8 * 7 * 7, 512)
        self.token_embedding = torch.nn.Embedding(49408, 16)
        self.text_proj = torch.nn.Linear(16, 512)

    @torch.jit.export
    def encode_image(self, image: torch.Tensor) -> torch.Tensor:
        return self.image_proj(self.patch(image).flatten(1))

    @torch.jit.export
    def encode_text(self, text: torch.Tensor) -> torch.Tensor:
        # Like CLIP: mean of the embeddings up to the end token (the largest id).
        x = self.token_embedding(text)
        end = text.argmax(dim=-1)
        mask = (torch.arange(text.shape[1])[None, :] <= end[:, None]).float()
        pooled = (x * mask[:, :, None]).sum(1) / mask.sum(1, keepdim=True)
        return self.text_proj(pooled)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.encode_image(image)


class NoMethods(torch.nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * 2


def round_bytes(t):
    return torch.clamp(torch.floor(t + 0.5), 0, 255)


def preprocess(rgb, w, h):
    """torchvision Resize(224, BICUBIC) + CenterCrop(224) + ToTensor + Normalize, with
    PIL's bicubic done by torch's antialiased bicubic, one axis at a time with 8-bit
    rounding in between, as PIL resamples 8-bit images (width first, then height)."""
    x = torch.from_numpy(rgb.reshape(h, w, 3).copy()).permute(2, 0, 1)[None].float()
    short, long = (w, h) if w <= h else (h, w)
    new_long = int(224 * long / short)
    nw, nh = (224, new_long) if w <= h else (new_long, 224)
    if nw != w:
        x = round_bytes(F.interpolate(x, size=(h, nw), mode="bicubic", align_corners=False,
                                      antialias=True))
    if nh != h:
        x = round_bytes(F.interpolate(x, size=(nh, nw), mode="bicubic", align_corners=False,
                                      antialias=True))
    top = int(round((nh - 224) / 2.0))
    left = int(round((nw - 224) / 2.0))
    x = x[0, :, top:top + 224, left:left + 224] / 255.0
    mean = torch.tensor(MEAN).view(3, 1, 1)
    std = torch.tensor(STD).view(3, 1, 1)
    return ((x - mean) / std).contiguous()


def save_atomic(module, path):
    """Writes path whole or not at all. Test processes running in parallel may write the
    same file at once, so each writer saves to its own temporary file in the same directory
    (never a shared fixed name) and renames it over path; the last rename wins, and every
    one of them installs a complete file."""
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(path) or ".",
                               prefix=os.path.basename(path) + ".", suffix=".tmp")
    os.close(fd)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it 0600; keep what a plain save gives
        module.save(tmp)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def main():
    cmd, args = sys.argv[1], sys.argv[2:]
    if cmd == "models":
        save_atomic(torch.jit.script(NoMethods()), os.path.join(args[0], "no_methods.pt"))
        save_atomic(torch.jit.script(TinyClip().eval()), os.path.join(args[0], "tiny_clip.pt"))
    elif cmd == "preprocess":
        for i in range(0, len(args), 4):
            w, h, rgb, out = int(args[i]), int(args[i + 1]), args[i + 2], args[i + 3]
            pixels = np.fromfile(rgb, dtype=np.uint8)
            preprocess(pixels, w, h).numpy().astype(np.float32).tofile(out)
    elif cmd == "encode":
        model = torch.jit.load(args[0])
        w, h = int(args[1]), int(args[2])
        img = preprocess(np.fromfile(args[3], dtype=np.uint8), w, h)[None]
        tok = torch.from_numpy(np.fromfile(args[4], dtype=np.int64)).view(1, 77)
        with torch.no_grad():
            out = torch.cat([model.encode_image(img), model.encode_text(tok)], 0)
        out.numpy().astype(np.float32).tofile(args[5])
    else:
        sys.exit("unknown command " + cmd)


if __name__ == "__main__":
    main()
