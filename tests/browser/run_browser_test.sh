#!/usr/bin/env bash
# ctest browser.viewer_site: results of the fixture dataset (browser-make-results), the
# site rar-eval view builds from them, and drive.py's checks of it in headless Chromium.
#   run_browser_test.sh RAR_EVAL BROWSER_MAKE_RESULTS DRIVE_PY
# Without chromium or chromedriver: exit 77 (ctest: skipped), but fail when CI=true.
# Screenshots go to $RAR_SCREENSHOT_DIR (default: the test's temp dir, removed when the test
# passes, kept and named when it fails).
set -euo pipefail
rar_eval=$1 make_results=$2 drive=$3

chromium=$(command -v chromium || command -v chromium-headless-shell || true)
chromedriver=$(command -v chromedriver || true)
if [ -z "$chromium" ] || [ -z "$chromedriver" ] || ! command -v python3 >/dev/null; then
  echo "browser test: needs chromium, chromedriver and python3 (tools/install-deps.sh --test)"
  [ "${CI:-}" = "true" ] && exit 1
  exit 77
fi

tmp=$(mktemp -d "${TMPDIR:-/tmp}/rar-browser-test-$$-XXXXXX")
# Kept when the test fails (results, site, screenshots), for a person to look at.
trap 'rc=$?; if [ $rc = 0 ]; then rm -rf "$tmp"; else echo "browser test: kept $tmp"; fi' EXIT
start=$(date +%s)
"$make_results" "$tmp/in" >"$tmp/make-results.log" 2>&1 || {
  cat "$tmp/make-results.log"
  exit 1
}
"$rar_eval" --data "$tmp/in/data" --work "$tmp/in/work" view \
  "$tmp/in/results-vlm" "$tmp/in/results-offline" --out "$tmp/site"
shots=${RAR_SCREENSHOT_DIR:-$tmp/screenshots}
python3 "$drive" --site "$tmp/site" --results "$tmp/in/results-vlm" \
  --results "$tmp/in/results-offline" --screenshots "$shots" \
  --chromium "$chromium" --chromedriver "$chromedriver"
echo "browser test: $(($(date +%s) - start)) s"
