"""Frequency-domain iterative learning control: reserved, empty today.

Planned (docs/method.md §6): FRFs and nominal models, the ZPETC learning filter and the
robustness filter Q (issue #11), and the ILC node that runs learning sessions (issue #12).
Trial analysis lives in rrr_bringup.analysis.
"""
