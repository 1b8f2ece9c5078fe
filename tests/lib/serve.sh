# Sourced by the shell stages (tests/schemathesis, tests/formats, tests/python-client): starts the
# server on a socket bound here and waits until it answers.
#
#   serve_lab LOG BIN serve ARGS...
#
# binds 127.0.0.1 on a free port, hands the socket to the server as its descriptor 3
# (`--listen-fd 3`), and returns once `GET /api/health` answers 200, with `url` (http://ADDR) and
# `pid` (the server's) set. Its stdout and stderr go to LOG. Nothing is read from the server's
# output to learn the address.
serve_lab() {
  local log="$1"; shift
  local portfile
  portfile="$(mktemp)"
  rm -f "$portfile"
  # Python binds (the shell cannot), writes the port, then becomes the server (exec).
  python3 tests/lib/listen.py "$portfile" "$@" >"$log" 2>&1 &
  pid=$!
  local port="" i
  for i in $(seq 600); do
    [ -s "$portfile" ] && { port="$(cat "$portfile")"; break; }
    kill -0 "$pid" 2>/dev/null || break
    sleep 0.05
  done
  rm -f "$portfile"
  if [ -z "$port" ]; then cat "$log" >&2; kill "$pid" 2>/dev/null || true; return 1; fi
  url="http://127.0.0.1:$port"
  for i in $(seq 600); do
    kill -0 "$pid" 2>/dev/null || { echo "the server exited before it was ready:" >&2; cat "$log" >&2; return 1; }
    if exec 9<>"/dev/tcp/127.0.0.1/$port" 2>/dev/null; then
      printf 'GET /api/health HTTP/1.1\r\nHost: 127.0.0.1:%s\r\nConnection: close\r\n\r\n' "$port" >&9
      local status=""
      read -r -t 5 _ status _ <&9 || true
      exec 9<&- 9>&-
      [ "$status" = 200 ] && return 0
    fi
    sleep 0.05
  done
  echo "the server did not answer its health check within 30 s:" >&2
  cat "$log" >&2
  return 1
}
