"""The seed report: one module per study, the claims and their verdicts, ``REPORT.md``.
Imports analysis and the layers below.
"""
