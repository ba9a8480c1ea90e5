# Two commands do all the set-up on a fresh machine: `make run` and `make test`.
PY      := .venv/bin/python
STAMP   := .venv/.installed
export MUJOCO_GL ?= egl

.PHONY: setup sysdeps run test lint format bench clean

setup: sysdeps $(STAMP)

# MuJoCo's EGL backend needs libEGL (glvnd) plus a vendor implementation: Mesa's on a CPU
# machine (llvmpipe through libgl1-mesa-dri), NVIDIA's on a GPU machine. Install only what is missing.
sysdeps:
	@if ! ldconfig -p | grep -q 'libEGL.so.1' || ! ldconfig -p | grep -q 'libEGL_mesa.so.0' \
	   || ! ls /usr/lib/x86_64-linux-gnu/dri/swrast_dri.so /usr/lib/*/dri/swrast_dri.so >/dev/null 2>&1; then \
	  echo "installing EGL/OpenGL system libraries"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
	    libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 libopengl0 >/dev/null; \
	fi

$(STAMP): pyproject.toml
	python3 -m venv .venv
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev,ecosystem]'
	touch $(STAMP)

# The first run a newcomer sees: DDPG+CMC on the reach task's state vector, dense reward, 300
# episodes x 2 seeds, a few minutes on the 2-core CPU; its plot shows the success rising.
# On a GPU machine the pixel run: `make run OBS=pixels EPISODES=2000`.
OBS      ?= state
EPISODES ?= 300
run: setup
	$(PY) -m experiments.run --preset fast --obs $(OBS) --reward dense --algo ddpg+cmc \
	    --episodes $(EPISODES) --seeds 2 --out runs/default --overwrite

test: setup
	$(PY) -m pytest -n 2 --dist loadgroup --durations=20

lint: setup
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

format: setup
	$(PY) -m ruff format .
	$(PY) -m ruff check --fix .

bench: setup
	$(PY) -m experiments.bench --suite cpu --quick --out runs/bench_cpu.json

clean:
	rm -rf .venv runs .cache .pytest_cache
