# The one CI definition is .ci/run (what the project's CI runs): this workflow runs the same script, so both install
# the same extras and run the same tests. Lint runs beside it.
name: ci
on: [push, pull_request]
jobs:
  lint:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with: {python-version: "3.11"}
      - run: pip install "ruff>=0.6"
      - run: ruff check graphmatic_pl tests benchmarks
  tests:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with: {python-version: "3.11"}
      # .ci/run pins torch==2.13.0; on a runner without a local CPU wheel, point pip at the CPU index first.
      - run: bash .ci/run
        env:
          PIP_EXTRA_INDEX_URL: https://download.pytorch.org/whl/cpu
