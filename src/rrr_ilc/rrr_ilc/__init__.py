"""Frequency-domain iterative learning control: FRFs, ZPETC learning filter, robustness filter, trial analysis."""
