#!/usr/bin/env bash
# toxiproxy (a TCP proxy that adds latency and resets) for the network tests, built from source
# with Go into .venv/bin/toxiproxy-server; does nothing when it is there already. Without Go it
# says so and exits 0: the tests that need the proxy skip with that reason.
set -euo pipefail
cd "$(dirname "$0")/.."
VERSION=v2.11.0
BIN=.venv/bin/toxiproxy-server
[ -x "$BIN" ] && exit 0
GO=$(command -v go || echo /usr/local/go/bin/go)
if [ ! -x "$GO" ]; then
  echo "setup: no Go toolchain: toxiproxy not installed (the link-fault tests will skip)"
  exit 0
fi
echo "setup: building toxiproxy $VERSION into $BIN"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
GOBIN="$tmp" "$GO" install "github.com/Shopify/toxiproxy/v2/cmd/server@$VERSION"
mv "$tmp/server" "$BIN"
