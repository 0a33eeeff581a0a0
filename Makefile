# kinbot — every entry point people and CI use. Each target runs `setup` first (idempotent).
SHELL := /bin/bash
PY := .venv/bin/python
ROUTER ?= tcp/127.0.0.1:7447
ROBOT ?= r1
X ?= 7.9
Y ?= 2.8

.PHONY: setup test test-firmware lint bench router demo explore up goal map replay clean

setup:
	@./deploy/setup.sh

test: setup
	@./deploy/run_tests.sh

test-firmware:
	@$(MAKE) -s -C firmware test

lint: setup
	@./deploy/lint.sh

bench: setup
	@$(PY) -m tests.bench

router: setup
	@$(PY) -m common.router --listen $(ROUTER)

# the main job: a whole mission in the simulator (see README)
demo: setup
	@$(PY) -m evaluation.demo $(if $(MAP),--map $(MAP))

# the robot maps the default world by itself (no map): runs/explore/map and its figures
explore: setup
	@$(PY) -m evaluation.explore $(if $(WORLD),--world $(WORLD))

# the console's address is printed alongside the launcher's start (it loads the console's
# config, ~0.5 s of imports the launch need not wait for)
up: setup
	@$(PY) -m services.console.url & $(PY) -m services.launch $(if $(FOXGLOVE),--profile all-in-one-foxglove) $(if $(RECORD_ALL),--record-all) $(if $(ROBOTS),--robots $(ROBOTS))

goal: setup
	@.venv/bin/zenoh --mode client --connect $(ROUTER) put -k kinbot/$(ROBOT)/goal --encoder msgpack -v '{"x": $(X), "y": $(Y)}'

# the default world's map from a fresh raw scan (make demo and make up build it when missing)
map: setup
	@$(PY) -m services.map_store.default_map

replay: setup
	@$(PY) -m services.recorder replay $(FILE) --connect $(ROUTER)

clean:
	rm -rf .bench .pytest_cache .mypy_cache .ruff_cache
	-$(MAKE) -s -C firmware clean
