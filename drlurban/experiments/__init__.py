"""Stage 6, the experiments: jobs and their runners (local processes, Ray), the reproduction,
the ablations, the success-rate table and its statistics, the plots, the demo.

The top of the pipeline: may import every stage, and no stage imports it.
"""
