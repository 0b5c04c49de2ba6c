"""pytest's settings for the notebooks run by nbmake.

The course assignments are not notebooks to run as they stand: the student versions have gaps
to fill, and the autograder copies are generated. tests/test_assignments.py checks them through
Otter instead (the solutions pass every check, the student versions are up to date, an unfilled
one scores 0).
"""

collect_ignore = ["assignments"]
