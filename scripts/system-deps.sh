#!/usr/bin/env bash
# Sourced by test.sh: the suite's browser test needs Debian's chromium and the under-load
# checks need stress-ng. Installed when missing and this user may (root with apt-get);
# otherwise those tests skip and say why.
missing=()
command -v chromium >/dev/null 2>&1 || missing+=(chromium)
command -v stress-ng >/dev/null 2>&1 || missing+=(stress-ng)
if [ "${#missing[@]}" -gt 0 ] && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "installing ${missing[*]} (Debian packages) for the browser and under-load tests"
    apt-get update -q >/dev/null || true
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
        "${missing[@]}" >/dev/null || echo "could not install ${missing[*]}: those tests skip"
fi
