# The dualarm fidelity gate as a CI job: install from the repository, run the paper suite,
# publish the summary, upload the report whatever the verdict. The job fails when a gating
# check fails (exit 1) or the input is bad (exit 2).
name: dualarm validate
on: [push, pull_request]
jobs:
  gate:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - uses: dtolnay/rust-toolchain@stable
      - name: Install dualarm (builds the Rust extension)
        run: python -m pip install .
      - name: Fidelity gate
        run: >
          dualarm validate --suite all
          --junit reports/junit.xml
          --summary-md "$GITHUB_STEP_SUMMARY"
      - name: Upload the report
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: dualarm-report
          path: |
            reports/all
            reports/junit.xml
