#!/usr/bin/env bash
# CALVIN's simulator for eval=calvin: calvin_env and tacto (the released data's rgb_tactile camera needs it),
# from their repositories at the commits CALVIN pins, installed into the project's venv. CALVIN's
# calvin_models is not needed (envs/calvin_scene.py has what the evaluation takes from it), and would not
# install beside this project (it pins torch 1.13, Lightning 1.8 and Hydra 1.1).
#   bash scripts/install_calvin.sh            # sources under third_party/, into .venv
#   CALVIN_SRC=/opt/calvin PYTHON=/path/to/python bash scripts/install_calvin.sh
set -euo pipefail

CALVIN_ENV_COMMIT=1431a46bd36bde5903fb6345e68b5ccc30def666  # mees/calvin's calvin_env submodule
TACTO_COMMIT=dd53360d9a8c186f0d6439372ec0be0fa5e21731       # calvin_env's tacto submodule
SRC=${CALVIN_SRC:-third_party}
PY=${PYTHON:-.venv/bin/python}

fetch() {  # fetch URL FOLDER COMMIT: a checkout of exactly COMMIT
    if [ ! -d "$2/.git" ]; then
        git clone --quiet "$1" "$2"
    fi
    git -C "$2" fetch --quiet origin "$3" 2>/dev/null || true
    git -C "$2" checkout --quiet "$3"
}

mkdir -p "$SRC"
fetch https://github.com/mees/calvin_env.git "$SRC/calvin_env" "$CALVIN_ENV_COMMIT"
fetch https://github.com/lukashermann/tacto.git "$SRC/tacto" "$TACTO_COMMIT"
"$PY" -m pip install -e "$SRC/tacto"
"$PY" -m pip install -e "$SRC/calvin_env"
"$PY" -c "from calvin_env.envs.play_table_env import get_env; from calvin_env.envs.tasks import Tasks; print('calvin_env installed')"
