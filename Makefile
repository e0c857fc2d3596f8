# clogsim: the two commands of the README.
#   make run    builds (installing libhdf5 when missing) and runs the main job
#   make test   builds and runs every test (what .ci/run calls)
CARGO ?= cargo
export PATH := $(CURDIR)/.venv/bin:$(HOME)/.cargo/bin:$(PATH)

.PHONY: run test deps bench report clean

deps:
	@./scripts/ensure-deps.sh

# Main job: validate the scenes, run the duct validation case to steady state, then the
# empty paper channel with its D/d = 1.25 constriction; results in out/.
run: deps
	$(CARGO) build --release --workspace --bins
	./target/release/clogsim check cases/paper-channel-empty.toml
	./target/release/clogsim run cases/duct-flow.toml
	./target/release/clogsim run cases/paper-channel-empty.toml

test: deps
	@./scripts/python-env.sh
	$(CARGO) build --workspace --bins
	$(CARGO) test --workspace
	$(CARGO) clippy --workspace --all-targets -- -D warnings
	$(CARGO) fmt --all --check

bench: deps
	$(CARGO) build --release --workspace --bins
	./target/release/clogsim bench fluid

report: deps
	$(CARGO) build --release --workspace --bins
	./target/release/clogsim report duct --out reports

clean:
	$(CARGO) clean
	rm -rf out .venv
