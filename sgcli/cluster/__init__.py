"""Running the pipeline's targets on a SLURM cluster.

``targets`` describes the Makefile's targets as steps of ``sgcli`` command
lines (``propose`` sharded); ``slurm`` writes their batch scripts, submits
them as a job array and a chain of ``--dependency=afterok`` jobs, and keeps
the submission's bookkeeping (which tasks finished) for ``sgcli slurm
resume``; ``env`` reads a job array's shard from SLURM's environment and
turns the scheduler's SIGTERM into a clean stop.
"""
