#!/bin/sh
# Install Debian's chromium for the viewer's browser tests (tests/export/test_viewer.py), if absent.
#
# Called by `make test`. As root on Debian/Ubuntu it runs apt-get; elsewhere it only says what
# is missing. It never fails: without chromium the browser tests are skipped with the reason.
# EETRACK_CHROMIUM=/path/to/chrome points the tests at another Chromium or Chrome.
if [ -n "${EETRACK_CHROMIUM:-}" ] || command -v chromium >/dev/null 2>&1 \
        || command -v chromium-browser >/dev/null 2>&1 || command -v google-chrome >/dev/null 2>&1
then
    exit 0
fi
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "installing chromium for the viewer's browser tests (apt-get) ..."
    if apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium \
            >/dev/null; then
        exit 0
    fi
fi
echo "chromium is not installed (and could not be): tests/export/test_viewer.py skips its browser" \
     "tests; install it with: apt-get install chromium" >&2
exit 0
