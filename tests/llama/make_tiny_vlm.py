#!/usr/bin/env python3
"""Writes a tiny random-weight vision-language model for llama.cpp's llama-server.

    python3 make_tiny_vlm.py --gguf-py DIR --out DIR

writes two GGUF files into --out:

  tiny-llm.gguf     a "llama" architecture text model: 2 layers, width 64, 4 heads, context
                    length 8192 in its metadata, a byte-level BPE vocabulary (tokenizer.ggml.model
                    "gpt2", pre-tokenizer "gpt-2": the 256 bytes in GPT-2's byte-to-unicode form,
                    a few merges, <|endoftext|> <|im_start|> <|im_end|>) and a ChatML
                    tokenizer.chat_template, so /v1/chat/completions works.
  tiny-mmproj.gguf  a multimodal projector: a CLIP ViT (image 32x32, patch 8 -> 16 image
                    tokens, 2 layers, width 64) with the LLaVA "mlp" projector (mm.0, GELU, mm.2)
                    whose output width is the text model's width (64).

Why: the tests need a real OpenAI-compatible multimodal server (llama-server built from source by
tools/build-llama-server.sh) and no model weights can be downloaded on these machines. The answers
of a random model are noise, but everything around them is real: the HTTP API, image decoding and
encoding, tokenization, context limits, grammars for response_format, streaming, slots.

The weights come from numpy's default_rng with a fixed seed and the writer adds nothing
time-dependent, so two runs give byte-identical files (about 0.8 MB in all, written in well under a
second). Each file is written under a temporary name in --out and renamed into place, so starters
running at the same time never see a partial file; the projector is renamed first, the text model
last. --gguf-py is llama.cpp's gguf-py directory (needs only numpy); it defaults to
$RAR_GGUF_PY, else the copy in the llama.cpp source tree tools/build-llama-server.sh clones.

Tensor names, shapes and keys follow llama.cpp at the node-llama-cpp 3.22.3 tag:
src/models/llama.cpp (text), tools/mtmd/clip.cpp, clip-impl.h and models/llava.cpp (projector).
Shapes below are numpy shapes, the reverse of ggml's ne order.
"""

import argparse
import os
import sys

SEED = 20240607

# text model
N_EMBD = 64
N_HEAD = 4
N_HEAD_KV = 4
N_FF = 128
N_LAYER = 2
N_CTX = 8192
ROPE_BASE = 10000.0
RMS_EPS = 1e-5

# vision tower
V_IMAGE = 32
V_PATCH = 8
V_EMBD = 64
V_HEAD = 4
V_FF = 128        # must differ from V_EMBD: clip.cpp swaps ffn up/down when ffn_down has ne[0] == n_embd
V_LAYER = 2       # llava uses the second to last layer, so 2 layers run 1
V_EPS = 1e-6
MM_HIDDEN = N_EMBD

CHAT_TEMPLATE = (
    "{%- for message in messages -%}"
    "{{- '<|im_start|>' + message['role'] + '\\n' + message['content'] + '<|im_end|>' + '\\n' -}}"
    "{%- endfor -%}"
    "{%- if add_generation_prompt -%}"
    "{{- '<|im_start|>assistant\\n' -}}"
    "{%- endif -%}"
)

SPECIALS = ["<|endoftext|>", "<|im_start|>", "<|im_end|>"]

# merges in byte-to-unicode form (Ġ = space, Ċ = newline); each merged token joins the vocabulary
MERGES = [
    ("Ġ", "t"), ("h", "e"), ("i", "n"), ("Ġ", "a"), ("e", "r"), ("o", "n"), ("Ġt", "he"),
    ("r", "e"), ("a", "t"), ("p", "a"), ("r", "t"), ("pa", "rt"), ("\"", ":"), ("{", "\""),
    ("Ġ", "\""), ("o", "r"), ("e", "n"), ("Ġ", "s"), ("Ċ", "Ċ"), ("Ġ", "Ġ"),
]


def bytes_to_unicode():
    """GPT-2's reversible byte -> printable unicode character map."""
    bs = (list(range(ord("!"), ord("~") + 1)) + list(range(ord("¡"), ord("¬") + 1))
          + list(range(ord("®"), ord("ÿ") + 1)))
    cs = bs[:]
    n = 0
    for b in range(256):
        if b not in bs:
            bs.append(b)
            cs.append(256 + n)
            n += 1
    return {b: chr(c) for b, c in zip(bs, cs)}


def vocabulary():
    b2u = bytes_to_unicode()
    tokens = [b2u[b] for b in range(256)]  # token id == byte value
    merges = []
    for a, b in MERGES:
        assert a in tokens and b in tokens, (a, b)
        assert a + b not in tokens, a + b
        tokens.append(a + b)
        merges.append(a + " " + b)
    n_normal = len(tokens)
    tokens += SPECIALS
    types = [1] * n_normal + [3] * len(SPECIALS)  # NORMAL, CONTROL
    return tokens, types, merges


def write_atomically(gguf, writer_fill, path, arch):
    tmp = "%s.tmp.%d" % (path, os.getpid())
    w = gguf.GGUFWriter(tmp, arch)
    try:
        writer_fill(w)
        w.write_header_to_file()
        w.write_kv_data_to_file()
        w.write_tensors_to_file()
        w.close()
        os.replace(tmp, path)
    except BaseException:
        w.close()
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    default_gguf_py = os.environ.get("RAR_GGUF_PY") or os.path.join(
        os.environ.get("RAR_LLAMA_CACHE")
        or os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "rar-eval"),
        "llama.cpp-node-llama-cpp-3.22.3", "src", "gguf-py")
    ap.add_argument("--gguf-py", default=default_gguf_py, help="llama.cpp gguf-py directory")
    ap.add_argument("--out", required=True, help="output directory")
    args = ap.parse_args()

    if not os.path.isfile(os.path.join(args.gguf_py, "gguf", "__init__.py")):
        sys.exit("make_tiny_vlm: no gguf package in %s (pass --gguf-py)" % args.gguf_py)
    sys.path.insert(0, args.gguf_py)
    import numpy as np
    import gguf

    os.makedirs(args.out, exist_ok=True)
    rng = np.random.default_rng(SEED)

    def w(*shape, scale=0.02):
        return (rng.standard_normal(shape) * scale).astype(np.float32)

    def ones(n):
        return np.ones((n,), dtype=np.float32)

    def zeros(n):
        return np.zeros((n,), dtype=np.float32)

    tokens, types, merges = vocabulary()
    n_vocab = len(tokens)
    bos, eos = tokens.index("<|endoftext|>"), tokens.index("<|im_end|>")

    # ---- projector (written first: the text model's presence means both are there) ----
    n_patches = (V_IMAGE // V_PATCH) ** 2

    def fill_mmproj(g):
        g.add_name("rar-eval tiny random mmproj")
        g.add_description("random weights, for tests only")
        g.add_file_type(0)  # all F32
        g.add_bool("clip.has_vision_encoder", True)
        g.add_bool("clip.has_audio_encoder", False)
        g.add_string("clip.projector_type", "mlp")
        g.add_uint32("clip.vision.image_size", V_IMAGE)
        g.add_uint32("clip.vision.patch_size", V_PATCH)
        g.add_uint32("clip.vision.embedding_length", V_EMBD)
        g.add_uint32("clip.vision.feed_forward_length", V_FF)
        g.add_uint32("clip.vision.block_count", V_LAYER)
        g.add_uint32("clip.vision.projection_dim", N_EMBD)
        g.add_uint32("clip.vision.attention.head_count", V_HEAD)
        g.add_float32("clip.vision.attention.layer_norm_epsilon", V_EPS)
        g.add_array("clip.vision.image_mean", [0.48145466, 0.4578275, 0.40821073])
        g.add_array("clip.vision.image_std", [0.26862954, 0.26130258, 0.27577711])
        g.add_bool("clip.use_gelu", False)  # gelu_quick, as CLIP

        g.add_tensor("v.patch_embd.weight", w(V_EMBD, 3, V_PATCH, V_PATCH))
        g.add_tensor("v.class_embd", w(V_EMBD))
        g.add_tensor("v.position_embd.weight", w(n_patches + 1, V_EMBD))
        g.add_tensor("v.pre_ln.weight", ones(V_EMBD))
        g.add_tensor("v.pre_ln.bias", zeros(V_EMBD))
        for i in range(V_LAYER):
            p = "v.blk.%d." % i
            for t in ("attn_q", "attn_k", "attn_v", "attn_out"):
                g.add_tensor(p + t + ".weight", w(V_EMBD, V_EMBD))
                g.add_tensor(p + t + ".bias", w(V_EMBD))
            g.add_tensor(p + "ln1.weight", ones(V_EMBD))
            g.add_tensor(p + "ln1.bias", zeros(V_EMBD))
            g.add_tensor(p + "ffn_up.weight", w(V_FF, V_EMBD))
            g.add_tensor(p + "ffn_up.bias", w(V_FF))
            g.add_tensor(p + "ffn_down.weight", w(V_EMBD, V_FF))
            g.add_tensor(p + "ffn_down.bias", w(V_EMBD))
            g.add_tensor(p + "ln2.weight", ones(V_EMBD))
            g.add_tensor(p + "ln2.bias", zeros(V_EMBD))
        g.add_tensor("mm.0.weight", w(MM_HIDDEN, V_EMBD))
        g.add_tensor("mm.0.bias", w(MM_HIDDEN))
        g.add_tensor("mm.2.weight", w(N_EMBD, MM_HIDDEN))
        g.add_tensor("mm.2.bias", w(N_EMBD))

    # ---- text model ----
    head_dim = N_EMBD // N_HEAD

    def fill_llm(g):
        g.add_name("rar-eval tiny random llm")
        g.add_description("random weights, for tests only")
        g.add_file_type(0)
        g.add_vocab_size(n_vocab)
        g.add_context_length(N_CTX)
        g.add_embedding_length(N_EMBD)
        g.add_block_count(N_LAYER)
        g.add_feed_forward_length(N_FF)
        g.add_head_count(N_HEAD)
        g.add_head_count_kv(N_HEAD_KV)
        g.add_rope_dimension_count(head_dim)
        g.add_rope_freq_base(ROPE_BASE)
        g.add_layer_norm_rms_eps(RMS_EPS)

        g.add_tokenizer_model("gpt2")
        g.add_tokenizer_pre("gpt-2")
        g.add_token_list(tokens)
        g.add_token_types(types)
        g.add_token_merges(merges)
        g.add_bos_token_id(bos)
        g.add_eos_token_id(eos)
        g.add_uint32("tokenizer.ggml.eot_token_id", eos)
        g.add_pad_token_id(bos)
        g.add_add_bos_token(False)
        g.add_add_eos_token(False)
        g.add_chat_template(CHAT_TEMPLATE)

        g.add_tensor("token_embd.weight", w(n_vocab, N_EMBD))
        for i in range(N_LAYER):
            p = "blk.%d." % i
            g.add_tensor(p + "attn_norm.weight", ones(N_EMBD))
            g.add_tensor(p + "attn_q.weight", w(N_HEAD * head_dim, N_EMBD))
            g.add_tensor(p + "attn_k.weight", w(N_HEAD_KV * head_dim, N_EMBD))
            g.add_tensor(p + "attn_v.weight", w(N_HEAD_KV * head_dim, N_EMBD))
            g.add_tensor(p + "attn_output.weight", w(N_EMBD, N_HEAD * head_dim))
            g.add_tensor(p + "ffn_norm.weight", ones(N_EMBD))
            g.add_tensor(p + "ffn_gate.weight", w(N_FF, N_EMBD))
            g.add_tensor(p + "ffn_up.weight", w(N_FF, N_EMBD))
            g.add_tensor(p + "ffn_down.weight", w(N_EMBD, N_FF))
        g.add_tensor("output_norm.weight", ones(N_EMBD))
        # The output layer 50x the others: the same argmax as at 0.02, but the logits far
        # apart, so that greedy decoding does not flip between near-ties when the server's
        # prompt cache changes the arithmetic by a rounding error (at 0.02 the same request
        # gave 83 or 84 tokens depending on the slot's cached prefix).
        g.add_tensor("output.weight", w(n_vocab, N_EMBD, scale=1.0))

    write_atomically(gguf, fill_mmproj, os.path.join(args.out, "tiny-mmproj.gguf"), "clip")
    write_atomically(gguf, fill_llm, os.path.join(args.out, "tiny-llm.gguf"), "llama")
    print(os.path.join(args.out, "tiny-llm.gguf"))
    print(os.path.join(args.out, "tiny-mmproj.gguf"))


if __name__ == "__main__":
    main()
