#!/usr/bin/env python3
"""Sends one kind of request to a llama-server and prints the HTTP status, the time and the body.
It produced the transcripts in NOTES.md.

    python3 probe.py BASE_URL CASE [--key KEY] [--jpeg FILE]

BASE_URL is what llama-server-ctl.sh prints (http://127.0.0.1:PORT/v1). CASE is one of
  health models textonly jpeg png schema200 schema2000 length mct jsonobj stream long
  concurrentN (N requests at once, 3000 tokens each, ignore_eos) sweep (40 schema requests)
The chat requests carry a system message and a user message with text and one image as a data URL
with "detail": "low": JPEG (--jpeg, default llama.cpp's tools/mtmd/test-1.jpeg, 640x488, from the
cache tools/build-llama-server.sh fills) or PNG (a 64x48 gradient made here). Standard library only;
proxies are bypassed (it only talks to 127.0.0.1).
"""
import argparse, base64, json, os, struct, sys, threading, time, urllib.error, urllib.request, zlib

HERE = os.path.dirname(os.path.abspath(__file__))
CACHE = os.environ.get("RAR_LLAMA_CACHE") or os.path.join(
    os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "rar-eval")
DEFAULT_JPEG = os.path.join(CACHE, "llama.cpp-node-llama-cpp-3.22.3", "src", "tools", "mtmd", "test-1.jpeg")
SCHEMA = json.load(open(os.path.join(HERE, "..", "..", "prompts", "response_format.json")))["json_schema"]["schema"]
SYSTEM = "You are a careful assistant. Answer with JSON."

opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))


def req(method, url, body=None, key=None, stream=False, timeout=600):
    data = json.dumps(body).encode() if body is not None else None
    r = urllib.request.Request(url, data=data, method=method)
    if data is not None:
        r.add_header("Content-Type", "application/json")
    if key is not None:
        r.add_header("Authorization", "Bearer " + key)
    t0 = time.time()
    try:
        resp = opener.open(r, timeout=timeout)
        if stream:
            return resp.status, [l.decode("utf-8", "replace").rstrip("\n") for l in resp], time.time() - t0
        return resp.status, resp.read().decode("utf-8", "replace"), time.time() - t0
    except urllib.error.HTTPError as e:
        return e.code, e.read().decode("utf-8", "replace"), time.time() - t0


def png_gradient(w=64, h=48):
    raw = b"".join(b"\x00" + bytes(v for x in range(w) for v in (x * 4, y * 5, 128)) for y in range(h))
    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xffffffff)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))


def show(status, out, dt):
    print("HTTP %s  (%.3f s)" % (status, dt))
    if isinstance(out, list):
        print("\n".join(out))
        return
    try:
        print(json.dumps(json.loads(out), indent=1, ensure_ascii=False))
    except ValueError:
        print(out)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("base")
    ap.add_argument("case")
    ap.add_argument("--key")
    ap.add_argument("--jpeg", default=DEFAULT_JPEG)
    a = ap.parse_args()
    base, key = a.base.rstrip("/"), a.key
    root = base[:-3] if base.endswith("/v1") else base
    images = {"jpeg": ("image/jpeg", lambda: open(a.jpeg, "rb").read()), "png": ("image/png", png_gradient)}

    def chat_body(fmt="jpeg", **extra):
        mime, get = images[fmt]
        url = "data:%s;base64,%s" % (mime, base64.b64encode(get()).decode())
        b = {"model": "my-requested-model",
             "messages": [{"role": "system", "content": SYSTEM},
                          {"role": "user", "content": [
                              {"type": "text", "text": "Which parts connect? List them."},
                              {"type": "image_url", "image_url": {"url": url, "detail": "low"}}]}],
             "temperature": 0, "seed": 7}
        b.update(extra)
        return b

    def chat(body, stream=False):
        return req("POST", base + "/chat/completions", body, key=key, stream=stream)

    def schema_rf():
        return {"type": "json_schema", "json_schema": {"name": "connections", "strict": True, "schema": SCHEMA}}

    c = a.case
    if c == "health":
        show(*req("GET", root + "/health", key=key))
    elif c == "models":
        show(*req("GET", base + "/models", key=key))
    elif c == "textonly":
        show(*chat({"model": "x", "messages": [{"role": "user", "content": "hello"}], "max_tokens": 8}))
    elif c in ("jpeg", "png"):
        show(*chat(chat_body(c, max_tokens=32)))
    elif c in ("schema200", "schema2000"):
        st, out, dt = chat(chat_body(max_tokens=int(c[6:]), response_format=schema_rf()))
        show(st, out, dt)
        try:
            content = json.loads(out)["choices"][0]["message"]["content"]
            json.loads(content)
            print("content is valid JSON: yes")
        except (ValueError, KeyError, TypeError) as e:
            print("content is valid JSON: NO (%s)" % e)
    elif c == "length":
        show(*chat(chat_body(max_tokens=64)))
    elif c == "mct":
        show(*chat(chat_body(max_completion_tokens=16)))
    elif c == "jsonobj":
        show(*chat(chat_body(max_tokens=200, response_format={"type": "json_object"})))
    elif c == "stream":
        show(*chat(chat_body(max_tokens=8, stream=True, stream_options={"include_usage": True}), stream=True))
    elif c == "long":
        b = chat_body(max_tokens=16)
        b["messages"][1]["content"][0]["text"] = "word " * 2000
        show(*chat(b))
    elif c.startswith("concurrent"):
        n = int(c[len("concurrent"):])
        res = [None] * n
        t0 = time.time()
        def one(i):
            st, out, _ = chat(chat_body(max_tokens=3000, temperature=1.0, seed=i, ignore_eos=True))
            res[i] = (st, time.time() - t0, out)
        threads = [threading.Thread(target=one, args=(i,)) for i in range(n)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        for i, (st, done, out) in enumerate(res):
            try:
                j = json.loads(out)
                info = "finish=%s completion_tokens=%s predicted_ms=%d" % (
                    j["choices"][0]["finish_reason"], j["usage"]["completion_tokens"], j["timings"]["predicted_ms"])
            except (ValueError, KeyError):
                info = out[:200]
            print("req %d: HTTP %s done at %.2f s  %s" % (i, st, done, info))
    elif c == "sweep":
        for mt in (200, 2000):
            for temp in (0, 1.0):
                t0, finish, valid, lens = time.time(), {}, 0, []
                for seed in range(20):
                    st, out, _ = chat(chat_body(max_tokens=mt, temperature=temp, seed=seed, response_format=schema_rf()))
                    j = json.loads(out)
                    fr = j["choices"][0]["finish_reason"]
                    finish[fr] = finish.get(fr, 0) + 1
                    lens.append(j["usage"]["completion_tokens"])
                    try:
                        json.loads(j["choices"][0]["message"]["content"])
                        valid += 1
                    except ValueError:
                        pass
                print("max_tokens=%d temperature=%s: 20 requests (seeds 0-19) in %.2f s, finish=%s, valid JSON %d/20, "
                      "completion_tokens %d-%d" % (mt, temp, time.time() - t0, finish, valid, min(lens), max(lens)))
    else:
        sys.exit("probe.py: unknown case %r" % c)


if __name__ == "__main__":
    main()
