# What `twrctl reproduce` regenerates, and from what: every file under results/ that git
# tracks is an output of exactly one item here (tests/test_reproduce.py checks it), and
# every study file under studies/ is an item's source.
#
# kind: study        a study file (studies/*.yaml): its .h5, .md, .csv and .png
#       roa          a region-of-attraction recipe (studies/roa/roa-*.yaml): .h5 and .png
#       soft-limits  the soft constraint's limits, cell by cell, from the table studies
#       provenance   the page saying which command and code version computed each item
# Outputs are paths from the repository root; `twrctl reproduce -o DIR` writes
# results/X as DIR/X. Items run in this order (soft-limits reuses the tables' cells).
items:
  - name: table-6-1
    kind: study
    sources: [studies/table-6-1.yaml]
    outputs: [results/tables/table-6-1.h5, results/tables/table-6-1.md,
              results/tables/table-6-1.csv, results/tables/table-6-1.png]
  - name: table-6-3
    kind: study
    sources: [studies/table-6-3.yaml]
    outputs: [results/tables/table-6-3.h5, results/tables/table-6-3.md,
              results/tables/table-6-3.csv, results/tables/table-6-3.png]
  - name: table-6-5
    kind: study
    sources: [studies/table-6-5.yaml]
    outputs: [results/tables/table-6-5.h5, results/tables/table-6-5.md,
              results/tables/table-6-5.csv, results/tables/table-6-5.png]
  - name: table-6-6
    kind: study
    sources: [studies/table-6-6.yaml]
    outputs: [results/tables/table-6-6.h5, results/tables/table-6-6.md,
              results/tables/table-6-6.csv, results/tables/table-6-6.png]
  - name: soft-limits
    kind: soft-limits
    sources: [studies/table-6-1.yaml, studies/table-6-3.yaml, studies/table-6-5.yaml,
              studies/table-6-6.yaml]
    outputs: [results/soft-limits/soft-limits.md, results/soft-limits/soft-limits.csv]
    # --check compares the CSV: rows by `key`, `angles` within the angle tolerance (the
    # stop limit's probes span stop_lo_deg .. stop_hi_deg), `exact` as text
    check:
      file: results/soft-limits/soft-limits.csv
      key: [table, cell]
      angles: [thesis_deg, stop_lo_deg, stop_hi_deg, hold_deg, hold_first_failing_deg]
      exact: [hold_first_failure]
  - name: period
    kind: study
    sources: [studies/period.yaml]
    outputs: [results/period/period.h5, results/period/period.md,
              results/period/period.csv, results/period/period.png]
  - name: wheel-rate
    kind: study
    sources: [studies/wheel-rate.yaml]
    outputs: [results/wheel-rate/wheel-rate.h5, results/wheel-rate/wheel-rate.md,
              results/wheel-rate/wheel-rate.csv, results/wheel-rate/wheel-rate.png]
  - name: ev3-torque-voltage
    kind: study
    sources: [studies/ev3-torque-voltage.yaml]
    outputs: [results/studies/ev3-torque-voltage.h5, results/studies/ev3-torque-voltage.md,
              results/studies/ev3-torque-voltage.csv, results/studies/ev3-torque-voltage.png]
  - name: roa-ev3-hard-8.3V
    kind: roa
    sources: [studies/roa/roa-ev3-hard-8.3V.yaml]
    outputs: [results/tables/roa-ev3-hard-8.3V.h5, results/tables/roa-ev3-hard-8.3V.png]
  - name: roa-ev3-unconstrained
    kind: roa
    sources: [studies/roa/roa-ev3-unconstrained.yaml]
    outputs: [results/tables/roa-ev3-unconstrained.h5,
              results/tables/roa-ev3-unconstrained.png]
  - name: provenance
    kind: provenance
    outputs: [results/tables/README.md]
