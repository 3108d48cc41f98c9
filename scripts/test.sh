#!/usr/bin/env bash
# Install everything the tests need (see install.sh) and run the default test suite in the
# same environment, one pytest worker per core (files kept whole on a worker, so module
# fixtures compile once). Extra arguments go to pytest.
set -uo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh --test || exit 1
source scripts/_env.sh
"$PY" -m pytest -n "${TUBEJAX_TEST_WORKERS:-auto}" --dist loadfile "$@"
rc=$?
if [ $rc -eq 5 ]; then echo "no tests were collected"; exit 1; fi
exit $rc
