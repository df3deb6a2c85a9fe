"""navlab report: one self-contained HTML page (figures, tables, statistics)
from a navlab run folder. `python3 -m navlab_report --help`; docs/report.md."""
