#!/usr/bin/env python3
"""The viewer site (rar-eval view) in a real headless Chromium.

    drive.py --site OUT --results DIR [--results DIR ...] [--screenshots DIR]

Python 3 standard library only. Starts chromedriver on a free 127.0.0.1 port (in its own
process group, killed on exit) and speaks WebDriver to it over HTTP. What it checks, each
against the results files read here on their own (not through rar-eval):

  - the index lists one tr.run per results dir, and each run page holds one tr.item per
    (config, item) of that run's results.jsonl, with the same config/item/category/status
    and F1 (data-*), also with JavaScript off (chromium --dump-dom, no WebDriver);
  - every a[href] and img[src] of the index, a run page, an item page and a comparison
    page resolves to an existing file, and every <img> decodes;
  - the run page's filters: category, status, free text and F1 maximum show exactly the
    rows of the results that match (and #shown-count says how many); clearing shows all;
    clicking the F1 header sorts the rows by F1; a comparison page of two configs has one
    row per item both have;
  - item pages: the overview image, one svg line per TP/FP/FN edge of the results line, the
    prompt, and thumbnails of what rag-images retrieved; a hostile model answer (script,
    closing tags, an <img onerror>) shows verbatim as text and runs nothing;
  - nothing is fetched but file:// and data: URLs (the performance log's
    Network.requestWillBeSent, and the pages' resource timing), the browser console has
    no SEVERE entry, and at 390 px the page does not scroll sideways;
  - screenshots of the index, a run page and item pages at 1280x900 and 390x844 (the first
    screen, NAME-SIZE.png, and the whole page, NAME-SIZE-full.png) go to --screenshots,
    for a person to look at (not compared).

Exit status 0 when every check passed, 1 otherwise (each failure is printed).
"""

import argparse
import base64
import html.parser
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.parse
import urllib.request

TIMEOUT_S = 30  # page loads and each WebDriver call; generous for a loaded CI machine
SIZES = {"desktop": (1280, 900), "phone": (390, 844)}
FINAL = {"ok", "parse_error", "skipped"}

failures = []


def check(ok, what):
    print(("PASS " if ok else "FAIL ") + what, flush=True)
    if not ok:
        failures.append(what)
    return ok


# ---------------------------------------------------------------------------------------
# The results, read independently of rar-eval (docs/FORMATS.md "Results").


def read_results(results_dir):
    """{(config, item): line}: the line that counts per pair (the last, except that a
    non-final line never replaces a final one)."""
    pairs = {}
    with open(os.path.join(results_dir, "results.jsonl"), encoding="utf-8") as f:
        for text in f:
            try:
                line = json.loads(text)
            except ValueError:
                continue
            if line.get("type") != "item":
                continue
            key = (line["config"], line["item"])
            old = pairs.get(key)
            if old and old["status"] in FINAL and line["status"] not in FINAL:
                continue
            pairs[key] = line
    return pairs


def f1_of(line):
    return float((line.get("metrics") or {}).get("f1", 0.0))


# ---------------------------------------------------------------------------------------
# WebDriver over HTTP.


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Driver:
    def __init__(self, chromedriver, log_path):
        self.log = open(log_path, "w")
        # The free port can be taken by another process before chromedriver binds it: then
        # chromedriver exits, and another port is tried.
        for attempt in range(3):
            self.port = free_port()
            self.proc = subprocess.Popen(
                [chromedriver, "--port=%d" % self.port, "--allowed-ips=127.0.0.1"],
                stdout=self.log, stderr=subprocess.STDOUT, start_new_session=True)
            self.base = "http://127.0.0.1:%d" % self.port
            deadline = time.time() + TIMEOUT_S
            while self.proc.poll() is None and time.time() < deadline:
                try:
                    if self.call("GET", "/status")["value"].get("ready"):
                        return
                except (OSError, urllib.error.URLError, ValueError, RuntimeError):
                    pass
                time.sleep(0.2)
            self.close(keep_log=True)
        raise RuntimeError("chromedriver did not become ready (see %s)" % log_path)

    def call(self, method, path, body=None):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.base + path, data=data, method=method,
                                     headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=TIMEOUT_S * 2) as r:
                return json.loads(r.read().decode())
        except urllib.error.HTTPError as e:
            raise RuntimeError("WebDriver %s %s: %s" % (method, path, e.read().decode()[:500]))

    def close(self, keep_log=False):
        # chromedriver and the browsers it started share its process group.
        try:
            os.killpg(self.proc.pid, signal.SIGTERM)
            self.proc.wait(timeout=10)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=10)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                pass
        if not keep_log:
            self.log.close()


class Session:
    def __init__(self, driver, chromium, profile_dir, javascript=True):
        self.d = driver
        caps = {
            "browserName": "chrome",
            "goog:chromeOptions": {
                "binary": chromium,
                "args": ["--headless=new", "--no-sandbox", "--disable-gpu",
                         "--disable-dev-shm-usage", "--no-first-run",
                         "--disable-background-networking", "--disable-extensions",
                         "--user-data-dir=" + profile_dir, "--window-size=1280,900"],
                # JavaScript off for the pages (a content setting): WebDriver's own
                # scripts, run through DevTools, still read the DOM.
                "prefs": {} if javascript else
                {"profile.managed_default_content_settings.javascript": 2},
            },
            "goog:loggingPrefs": {"browser": "ALL", "performance": "ALL"},
            "pageLoadStrategy": "normal",
        }
        value = driver.call("POST", "/session", {"capabilities": {"alwaysMatch": caps}})["value"]
        self.path = "/session/" + value["sessionId"]
        self.call("POST", "/timeouts", {"pageLoad": TIMEOUT_S * 1000, "script": TIMEOUT_S * 1000})

    def call(self, method, path, body=None):
        return self.d.call(method, self.path + path, body)["value"]

    def js(self, script, *args):
        return self.call("POST", "/execute/sync", {"script": script, "args": list(args)})

    def cdp(self, cmd, params):
        return self.call("POST", "/goog/cdp/execute", {"cmd": cmd, "params": params})

    def viewport(self, width, height):
        self.cdp("Emulation.setDeviceMetricsOverride",
                 {"width": width, "height": height, "deviceScaleFactor": 1,
                  "mobile": width < 600})

    def open(self, url):
        self.call("POST", "/url", {"url": url})
        deadline = time.time() + TIMEOUT_S
        while self.js("return document.readyState") != "complete":
            if time.time() > deadline:
                raise RuntimeError("%s: not loaded after %d s" % (url, TIMEOUT_S))
            time.sleep(0.1)
        # Lazy images load only near the viewport: load them all, so that every image is
        # checked and in the screenshots, and wait until each has loaded or failed.
        self.js("document.querySelectorAll('img[loading=lazy]').forEach(i => i.loading = 'eager')")
        while not self.js("return [...document.images].every(i => i.complete)"):
            if time.time() > deadline:
                raise RuntimeError("%s: images not loaded after %d s" % (url, TIMEOUT_S))
            time.sleep(0.1)

    def logs(self, kind):
        return self.call("POST", "/se/log", {"type": kind})

    def screenshot(self, path, full_page=False, at=None):
        """The viewport, with full_page the whole page (at most 8000 px tall), or with
        `at` (a CSS selector) one viewport's height of the page from that element down."""
        if at:
            y, w, h = self.js("return [document.querySelector(arguments[0]).getBoundingClientRect().top"
                              " + scrollY, innerWidth, innerHeight]", at)
            data = self.cdp("Page.captureScreenshot",
                            {"format": "png", "captureBeyondViewport": True,
                             "clip": {"x": 0, "y": y, "width": w, "height": h, "scale": 1}})["data"]
        elif full_page:
            w, h = self.js("return [document.documentElement.scrollWidth,"
                           " document.documentElement.scrollHeight]")
            data = self.cdp("Page.captureScreenshot",
                            {"format": "png", "captureBeyondViewport": True,
                             "clip": {"x": 0, "y": 0, "width": w, "height": min(h, 8000),
                                      "scale": 1}})["data"]
        else:
            data = self.call("GET", "/screenshot")
        with open(path, "wb") as f:
            f.write(base64.b64decode(data))

    def delete(self):
        try:
            self.d.call("DELETE", self.path)
        except RuntimeError:
            pass


# ---------------------------------------------------------------------------------------
# Page checks.


def file_url(path):
    return "file://" + urllib.parse.quote(os.path.abspath(path))


def url_path(url):
    return urllib.parse.unquote(urllib.parse.urlsplit(url).path)


def check_links(s, page):
    """Every a[href] and img[src] resolves to an existing file; every <img> decoded."""
    refs = s.js("""return [...document.querySelectorAll('a[href]')].map(a => a.href)
                     .concat([...document.querySelectorAll('img[src]')].map(i => i.src))""")
    raw = s.js("""return [...document.querySelectorAll('a[href]')].map(a => a.getAttribute('href'))
                    .concat([...document.querySelectorAll('img[src]')].map(i => i.getAttribute('src')))""")
    absolute = [r for r in raw if not r.startswith("data:") and
                (r.startswith("/") or urllib.parse.urlsplit(r).scheme)]
    check(not absolute, "%s: every link and image is relative%s"
          % (page, (" (not: %s)" % absolute[:5]) if absolute else ""))
    check(s.js("return !!document.querySelector('meta[name=viewport]')"),
          "%s: has <meta name=viewport>" % page)
    bad = []
    for ref in refs:
        scheme = urllib.parse.urlsplit(ref).scheme
        if scheme == "data":
            continue
        if scheme != "file" or not os.path.exists(url_path(ref)):
            bad.append(ref)
    check(not bad, "%s: all %d links and images resolve to files%s"
          % (page, len(refs), (" (not: %s)" % bad[:5]) if bad else ""))
    broken = s.js("""return [...document.images].filter(i => !i.complete || i.naturalWidth == 0)
                     .map(i => i.src)""")
    check(not broken, "%s: every image decodes%s" % (page, (" (not: %s)" % broken[:5]) if broken else ""))


def check_no_sideways_scroll(s, page):
    w = s.js("return [document.documentElement.scrollWidth, window.innerWidth]")
    check(w[0] <= w[1] + 1, "%s at 390 px: no sideways page scroll (content %d px, viewport %d px)"
          % (page, w[0], w[1]))


def visible_rows(s):
    return s.js("""return [...document.querySelectorAll('#items tr.item')]
                     .filter(r => !r.hidden && getComputedStyle(r).display != 'none')
                     .map(r => [r.dataset.config, r.dataset.item])""")


def set_filter(s, element_id, value):
    """Sets a filter control the way a person would end up with it, and fires the events
    the page listens for; returns False when the control or the option is missing."""
    return s.js("""
        const el = document.getElementById(arguments[0]);
        if (!el) return false;
        if (el.tagName == 'SELECT' && arguments[1] !== '' &&
            ![...el.options].some(o => o.value == arguments[1])) return false;
        el.value = arguments[1];
        el.dispatchEvent(new Event('input', {bubbles: true}));
        el.dispatchEvent(new Event('change', {bubbles: true}));
        return true""", element_id, value)


def check_filter(s, name, element_id, value, expected_pairs, total):
    if not check(set_filter(s, element_id, value), "run page: #%s has a control/option for %r"
                 % (element_id, value)):
        return
    shown = sorted(map(tuple, visible_rows(s)))
    check(shown == sorted(expected_pairs), "run page: filter %s=%r shows the %d matching rows (shown %d)"
          % (name, value, len(expected_pairs), len(shown)))
    count = s.js("const e = document.getElementById('shown-count'); return e ? e.textContent : null")
    check(count is not None and count.strip().split()[0] == str(len(expected_pairs)) if count else False,
          "run page: #shown-count says %d for %s=%r (says %r)" % (len(expected_pairs), name, value, count))
    set_filter(s, element_id, "")
    check(len(visible_rows(s)) == total, "run page: clearing %s shows all %d rows again" % (name, total))


def run_page_rows(s):
    return s.js("""return [...document.querySelectorAll('#items tr.item')].map(r => ({
        config: r.dataset.config, item: r.dataset.item, category: r.dataset.category,
        status: r.dataset.status, parse: r.dataset.parse, bucket: r.dataset.bucket,
        f1: r.dataset.f1,
        link: (r.querySelector('a.item-link') || {}).href || null}))""")


def check_run_rows(page, rows, pairs):
    """The rows are exactly the run's (config, item) pairs, with the results' values."""
    got = sorted((r["config"], r["item"]) for r in rows)
    check(got == sorted(pairs), "%s: %d tr.item rows = the %d (config, item) lines of results.jsonl"
          % (page, len(rows), len(pairs)))
    wrong = []
    for r in rows:
        line = pairs.get((r["config"], r["item"]))
        if not line:
            continue
        try:
            f1_ok = abs(float(r["f1"]) - f1_of(line)) <= 0.0005
        except (TypeError, ValueError):
            f1_ok = False
        if r["category"] != line["category"] or r["status"] != line["status"] or not f1_ok:
            wrong.append((r, line["category"], line["status"], f1_of(line)))
    check(not wrong, "%s: every row's category, status and F1 match its results line%s"
          % (page, (" (not: %s)" % wrong[:3]) if wrong else ""))


class DomRows(html.parser.HTMLParser):
    """tr.item rows of a --dump-dom page: their data-* attributes and whether hidden."""

    def __init__(self):
        super().__init__()
        self.rows = []
        self.runs = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        classes = (a.get("class") or "").split()
        if tag == "tr" and "item" in classes:
            self.rows.append(a)
        if tag == "tr" and "run" in classes:
            self.runs.append(a)


def dump_dom(chromium, url, profile_dir):
    """The DOM after load as chromium --dump-dom prints it. (It reads the DOM with a
    script, so with --blink-settings=scriptEnabled=false it prints nothing: the pass with
    JavaScript off goes through WebDriver instead, see without_javascript.)"""
    args = [chromium, "--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run",
            "--disable-dev-shm-usage", "--disable-background-networking",
            "--user-data-dir=" + profile_dir]
    proc = subprocess.Popen(args + ["--dump-dom", url], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=TIMEOUT_S * 2)
    finally:  # chromium and its helper processes, also when it hung
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
    parser = DomRows()
    parser.feed(out.decode("utf-8", "replace"))
    return parser


# ---------------------------------------------------------------------------------------


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[1])
    ap.add_argument("--site", required=True, help="the rar-eval view --out dir")
    ap.add_argument("--results", action="append", required=True, help="a results dir of the site")
    ap.add_argument("--screenshots", help="dir for the PNGs (default: a temp dir, printed)")
    ap.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium")
    ap.add_argument("--chromedriver", default=shutil.which("chromedriver") or "/usr/bin/chromedriver")
    args = ap.parse_args()

    tmp = tempfile.mkdtemp(prefix="rar-browser-%d-" % os.getpid())
    shots = args.screenshots or tempfile.mkdtemp(prefix="rar-browser-shots-")
    os.makedirs(shots, exist_ok=True)
    results = {os.path.basename(os.path.normpath(r)): read_results(r) for r in args.results}
    t0 = time.time()

    # A timeout (ctest's) or ^C stops the test through the finally below, which kills
    # chromedriver's process group (it runs in a session of its own).
    def stop(signum, frame):
        raise KeyboardInterrupt("signal %d" % signum)
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGHUP, stop)
    driver = Driver(args.chromedriver, os.path.join(tmp, "chromedriver.log"))
    s = None
    try:
        s = Session(driver, args.chromium, os.path.join(tmp, "profile"))
        links = drive(s, args, results, shots, tmp)
        # Everything the pages asked for, over the whole session.
        urls = [json.loads(e["message"])["message"] for e in s.logs("performance")]
        # (Chromium's own new-tab page, open before the first navigation, is not the site:
        # its requests are made by a chrome:// document.)
        urls = [m["params"]["request"]["url"] for m in urls
                if m.get("method") == "Network.requestWillBeSent"
                and not m["params"].get("documentURL", "").startswith("chrome://")]
        off = [u for u in urls if not (u.startswith("file://") or u.startswith("data:"))]
        check(urls and not off, "network: all %d requests are file:// or data:%s"
              % (len(urls), (" (not: %s)" % off[:5]) if off else ""))
        s.delete()
        s = Session(driver, args.chromium, os.path.join(tmp, "profile-nojs"), javascript=False)
        without_javascript(s, links, results)
    except Exception as e:  # a broken page or browser is a failure, named, not a traceback
        check(False, "browser session: %s: %s" % (type(e).__name__, e))
    finally:
        if s:
            s.delete()
        driver.close()
    print("screenshots: %s" % shots)
    print("browser checks: %d failed, %.1f s" % (len(failures), time.time() - t0))
    shutil.rmtree(tmp, ignore_errors=True)  # the browser profiles and chromedriver's log
    return 1 if failures else 0


def drive(s, args, results, shots, tmp):
    site = os.path.abspath(args.site)
    index_url = file_url(os.path.join(site, "index.html"))
    severe = []

    def console(page):
        entries = [e for e in s.logs("browser") if e.get("level") == "SEVERE"]
        check(not entries, "%s: no console errors%s" % (page, (" (%s)" % entries[:3]) if entries else ""))
        resources = s.js("return performance.getEntriesByType('resource').map(e => e.name)")
        off = [u for u in resources if not (u.startswith("file:") or u.startswith("data:"))]
        check(not off, "%s: resource timing lists only file:/data: URLs%s"
              % (page, (" (not: %s)" % off[:5]) if off else ""))

    def shoot(name, url, sections=()):
        for label, (w, h) in SIZES.items():
            s.viewport(w, h)
            s.open(url)
            if label == "phone":
                check_no_sideways_scroll(s, name)
                # Key-value tables (an item's metrics) have two columns: they fit a phone
                # without sideways scrolling (their long values wrap).
                wide = s.js("""return [...document.querySelectorAll('table.kv')]
                                 .filter(t => t.scrollWidth > t.parentElement.clientWidth + 1).length""")
                check(wide == 0, "%s at 390 px: every key-value table fits the width (%d do not)" % (name, wide))
            s.screenshot(os.path.join(shots, "%s-%s.png" % (name, label)))
            s.screenshot(os.path.join(shots, "%s-%s-full.png" % (name, label)), full_page=True)
            for section in sections:
                s.screenshot(os.path.join(shots, "%s-%s-%s.png" % (name, section, label)),
                             at="#" + section)
        s.viewport(*SIZES["desktop"])
        s.open(url)
        console("%s (screenshots)" % name)  # so that their log entries are not the next page's

    # Index.
    s.viewport(*SIZES["desktop"])
    s.open(index_url)
    runs = s.js("""return [...document.querySelectorAll('#runs tr.run')].map(r => ({
        run: r.dataset.run, link: (r.querySelector('a.run-link') || {}).href || null}))""")
    check(len(runs) == len(results), "index: %d tr.run rows for the %d results dirs" % (len(runs), len(results)))
    check(all(r["link"] for r in runs), "index: every run row has a.run-link")
    check_links(s, "index")
    console("index")
    shoot("index", index_url)

    # Run pages: each matched to the results dir holding exactly its rows.
    runs_seen = {}
    for r in runs:
        if not r["link"]:
            continue
        s.open(r["link"])
        rows = run_page_rows(s)
        pairs = {(x["config"], x["item"]) for x in rows}
        match = [name for name, p in results.items() if set(p) == pairs]
        if not check(len(match) == 1, "run %s: its rows are those of one results dir (%s)"
                     % (r["run"], match or "none")):
            continue
        runs_seen[match[0]] = (r, rows)
        check_run_rows("run %s" % r["run"], rows, results[match[0]])
        check_links(s, "run %s" % r["run"])
        console("run %s" % r["run"])
    links = {"index": index_url, "runs": {n: r["link"] for n, (r, _) in runs_seen.items()}}
    if not runs_seen:
        return links

    # The run with the VLM answers (the hostile one) is the one looked at closely.
    def has_hostile(name):
        return any("__pwned" in (l.get("raw_text") or "") for l in results[name].values())
    name = next((n for n in runs_seen if has_hostile(n)), next(iter(runs_seen)))
    run, rows = runs_seen[name]
    pairs = results[name]
    total = len(pairs)
    s.open(run["link"])
    shoot("run", run["link"], sections=("item-table", "paired-tests"))

    # Filters.
    categories = sorted({l["category"] for l in pairs.values()})
    check_filter(s, "category", "filter-category", categories[0],
                 [k for k, l in pairs.items() if l["category"] == categories[0]], total)
    statuses = sorted({l["status"] for l in pairs.values()})
    check_filter(s, "status", "filter-status", statuses[-1],
                 [k for k, l in pairs.items() if l["status"] == statuses[-1]], total)
    parses = sorted({l.get("parse_strategy") for l in pairs.values() if l.get("parse_strategy")})
    if parses:  # the rarest strategy, so that the filter has something to leave out
        rare = min(parses, key=lambda p: (sum(l.get("parse_strategy") == p for l in pairs.values()), p))
        check_filter(s, "parse", "filter-parse", rare,
                     [k for k, l in pairs.items() if l.get("parse_strategy") == rare], total)
    item = sorted(pairs)[0][1]
    check_filter(s, "text", "filter-text", item,
                 [k for k in pairs if item in k[1] or item in k[0]], total)
    f1s = sorted({round(f1_of(l), 3) for l in pairs.values()})
    if len(f1s) > 1:  # a threshold between two values, so < and <= agree
        cut = (f1s[len(f1s) // 2 - 1] + f1s[len(f1s) // 2]) / 2
        check_filter(s, "F1 max", "filter-f1-max", "%.4f" % cut,
                     [k for k, l in pairs.items() if f1_of(l) <= cut], total)

    # Sorting by F1: a real click on the header.
    th = s.call("POST", "/element", {"using": "css selector", "value": "#items th[data-sort=f1]"})
    eid = next(iter(th.values()))
    for click in (1, 2):
        s.call("POST", "/element/%s/click" % eid, {})
        order = [float(x["f1"]) for x in run_page_rows(s) if x["f1"] not in (None, "")]
        up = all(a <= b for a, b in zip(order, order[1:]))
        down = all(a >= b for a, b in zip(order, order[1:]))
        check(up or down, "run page: click %d on the F1 header sorts the rows by F1 (%s)"
              % (click, "ascending" if up else "descending" if down else order))
    console("run page (filters, sort)")

    # The DOM as chromium --dump-dom prints it (no WebDriver): every row, none hidden.
    dom = dump_dom(args.chromium, run["link"], os.path.join(tmp, "dump-run"))
    got = sorted((a.get("data-config"), a.get("data-item")) for a in dom.rows)
    hidden = [a for a in dom.rows if "hidden" in a]
    check(got == sorted(pairs) and not hidden, "--dump-dom of the run page: all %d rows, none hidden (%d, %d hidden)"
          % (total, len(got), len(hidden)))
    dom = dump_dom(args.chromium, index_url, os.path.join(tmp, "dump-index"))
    check(len(dom.runs) == len(results), "--dump-dom of the index: %d tr.run" % len(dom.runs))

    # Item pages: the hostile answer's, and one with retrieved manuals.
    by_pair = {(x["config"], x["item"]): x for x in rows}
    hostile = next((k for k, l in pairs.items() if "__pwned" in (l.get("raw_text") or "")), None)
    rag = next((k for k, l in sorted(pairs.items()) if l.get("retrieved") and l.get("status") == "ok"), None)
    for label, key in (("hostile item", hostile), ("rag item", rag)):
        if not check(key is not None, "results: %s line present" % label):
            continue
        line = pairs[key]
        link = by_pair[key]["link"]
        if not check(bool(link), "%s %s: the run page links its item page" % (label, key)):
            continue
        s.open(link)
        page = "%s page %s" % (label, "/".join(key))
        text = s.js("const e = document.getElementById('raw-answer'); return e ? e.textContent : null")
        check(text is not None and text.strip() == (line.get("raw_text") or "").strip(),
              "%s: #raw-answer holds the answer verbatim" % page)
        check(s.js("return document.querySelectorAll('#raw-answer *').length") == 0,
              "%s: #raw-answer holds text only, no elements" % page)
        check(s.js("return typeof window.__pwned") == "undefined", "%s: window.__pwned is undefined" % page)
        m = line.get("metrics") or {}
        for kind in ("tp", "fp", "fn"):
            n = s.js("return document.querySelectorAll('svg#graph line.edge.%s').length" % kind)
            check(n == m.get(kind), "%s: %d svg#graph line.edge.%s = metrics.%s %s" % (page, n, kind, kind, m.get(kind)))
        check(s.js("const i = document.getElementById('overview'); return !!i && i.naturalWidth > 0"),
              "%s: img#overview shows" % page)
        check(bool(s.js("const p = document.getElementById('prompt'); return p ? p.textContent.trim() : ''")),
              "%s: #prompt is not empty" % page)
        sent = [part for m in (line.get("prompt") or []) for part in (m.get("content") or [])
                if isinstance(part, dict) and "image" in part]
        shown = s.js("return (document.getElementById('prompt').textContent.match(/\\[image \\d+/g) || []).length")
        check(shown == len(sent), "%s: #prompt marks the %d images the results line says were sent (%d)"
              % (page, len(sent), shown))
        thumbs = s.js("return document.querySelectorAll('#retrieved img.thumb').length")
        if line.get("retrieved"):
            check(thumbs >= 1, "%s: #retrieved shows %d thumbnails (retrieved %s)" % (page, thumbs, line["retrieved"]))
        check_links(s, page)
        console(page)
        links.setdefault("items", []).append(link)
        if label == "rag item":
            shoot("item", link, sections=("graph", "retrieved"))
        if label == "hostile item":
            shoot("item-hostile", link)

    # A comparison page.
    # A comparison page of two configs of the results (not a floor): one tr.pair per item
    # both have.
    s.open(run["link"])
    links_ab = s.js("""return [...document.querySelectorAll('#paired tr')]
        .filter(r => r.querySelector('a.compare-link'))
        .map(r => [r.cells[0].textContent.trim(), r.cells[1].textContent.trim(),
                   r.querySelector('a.compare-link').href])""")
    configs = {k[0] for k in pairs}
    pick = next((x for x in links_ab if x[0] in configs and x[1] in configs), None)
    compare = pick[2] if pick else None
    if check(bool(compare), "run page: #paired links a comparison page of two configs of the results"):
        s.open(compare)
        got = sorted(s.js("return [...document.querySelectorAll('#comparison tr.pair')].map(r => r.dataset.item)"))
        both = sorted({i for c, i in pairs if c == pick[0]} & {i for c, i in pairs if c == pick[1]})
        check(got == both, "comparison page %s vs %s: one tr.pair per item both have (%d, expected %d)"
              % (pick[0], pick[1], len(got), len(both)))
        check_links(s, "comparison page")
        console("comparison page")
        shoot("compare", compare)
        links["compare"] = compare
    return links


def without_javascript(s, links, results):
    """The pages with JavaScript off: the rows, the answer and the graph are in the HTML;
    a click on a sort header does nothing (the proof that the page's script is off)."""
    s.open(links["index"])
    n = s.js("return document.querySelectorAll('#runs tr.run').length")
    check(n == len(results), "JavaScript off: index lists %d tr.run" % n)
    for name, url in sorted(links["runs"].items()):
        s.open(url)
        rows = run_page_rows(s)
        check_run_rows("JavaScript off: run %s" % name, rows, results[name])
        hidden = s.js("return [...document.querySelectorAll('#items tr.item')].filter(r => r.hidden).length")
        check(hidden == 0, "JavaScript off: run %s: no row hidden" % name)
        th = s.call("POST", "/element", {"using": "css selector", "value": "#items th[data-sort=f1]"})
        s.call("POST", "/element/%s/click" % next(iter(th.values())), {})
        check(s.js("return document.querySelector('#items th[data-sort=f1]').getAttribute('aria-sort')") is None,
              "JavaScript off: run %s: the page's script did not run (a sort click does nothing)" % name)
    for url in links.get("items", []):
        s.open(url)
        ok = s.js("""return !!document.querySelector('#raw-answer') &&
                            document.querySelectorAll('svg#graph line.edge').length > 0 &&
                            typeof window.__pwned == 'undefined'""")
        check(ok, "JavaScript off: item page %s shows the answer and the graph" % os.path.basename(url_path(url)))
    if links.get("compare"):
        s.open(links["compare"])
        check(s.js("return document.querySelectorAll('#comparison tr').length") > 1,
              "JavaScript off: comparison page has rows")


if __name__ == "__main__":
    sys.exit(main())
