# Sourced by the Python stages (tests/schemathesis, tests/formats, tests/python-client) and by
# tests/venvs, which tests/run starts in the background while cargo builds:
#
#   ensure_venv DIR REQUIREMENTS
#
# makes DIR a venv with exactly REQUIREMENTS (a `pip freeze` of a working venv, every package
# pinned) installed, unless it already is one: a copy of REQUIREMENTS is written into DIR only
# after pip succeeded, so a venv whose install failed or was cut short is made again. Debian's
# python3-venv is installed with apt-get when the interpreter has no venv module.
ensure_venv() {
  local venv="$1" reqs="$2"
  if cmp -s "$reqs" "$venv/requirements.txt" 2>/dev/null; then return 0; fi
  if ! python3 -m venv --help >/dev/null 2>&1 || ! python3 -c "import ensurepip" 2>/dev/null; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3-venv
  fi
  rm -rf "$venv"
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q --disable-pip-version-check -r "$reqs"
  cp "$reqs" "$venv/requirements.txt"
}
