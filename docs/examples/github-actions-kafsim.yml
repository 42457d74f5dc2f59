# .github/workflows/kafsim.yml: gate every push and pull request on the team's kafsim scenarios.
# kafsim test exits 1 when a case fails (the job fails), writes JUnit for the test-report step and
# a report folder (index.md, a PNG and the MCAP recording of each failed case) kept as an artifact.
name: kafsim scenarios
on: [push, pull_request]

jobs:
  scenarios:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: Install kafsim (with Dask, for --scheduler)
        # kafsim is not on PyPI: install it from your kafsim repository (YOUR-ORG/kafsim is a
        # placeholder; pin a tag or commit with @...), or from a wheel: 'kafsim[cluster] @ file:///...whl'
        run: pip install "kafsim[cluster] @ ${KAFSIM_GIT}"
        env:
          KAFSIM_GIT: git+https://github.com/YOUR-ORG/kafsim.git
      - name: Run the scenario suite
        run: kafsim test scenarios/ --junit build/junit.xml --report build/kafsim-report
      - name: Publish the test results
        if: always()                                # also when a case failed
        uses: mikepenz/action-junit-report@v4
        with:
          report_paths: build/junit.xml
      - name: Keep the report (plots and recordings of failed cases)
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: kafsim-report
          path: build/kafsim-report
