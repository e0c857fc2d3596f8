# clogsim: the two commands of the README.
#   make run    builds (installing libhdf5 when missing) and runs the main job
#   make test   builds and runs every test (what .ci/run calls)
CARGO ?= cargo
export PATH := $(CURDIR)/.venv/bin:$(HOME)/.cargo/bin:$(PATH)

.PHONY: run test deps bench report clean

deps:
	@./scripts/ensure-deps.sh

# Main job: the quick demo (cases/demo.toml): 5 stiff capsules at a D/d = 1.25 constriction —
# three pass one by one, then a pair plugs the opening (a clog); results, summary.json and the
# PNG figures in out/demo/.
run: deps
	$(CARGO) build --release --workspace --bins
	./target/release/clogsim run cases/demo.toml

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
