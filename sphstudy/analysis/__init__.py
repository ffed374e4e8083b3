"""Reading results: reductions, tables, figures and the decision rules.  Reads campaign's
files and schema; writes nothing a run needs.
"""
