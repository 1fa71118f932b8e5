# vprscale's workflow profile: Snakemake reads it on every run of workflow/Snakefile (unless
# --workflow-profile names another or none). Command-line options override it.
#
# Most rules run their stage in a thread of the Snakemake process (`run:` with
# vprscale.log.run_stage) instead of a Python process of their own, which skips 0.5-1.5 s of
# interpreter start and imports per job. Without force-use-threads, Snakemake would start a whole
# new Snakemake for each such job instead (about 2 s each): the results are the same, the run is
# slower.
force-use-threads: true

# The report's two files, which only `snakemake --report` reads: with them the report opens on
# its results page (workflow/report/workflow.rst: what was run, the headline tables) instead of
# the rule graph, which stays under "Workflow", and that page uses the window's width.
report-metadata: ../../report/metadata.yaml
report-stylesheet: ../../report/report.css
