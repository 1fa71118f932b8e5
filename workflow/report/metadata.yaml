# `snakemake --report`'s landing page (workflow/profiles/default names this file). With any entry
# here, Snakemake's report opens on the workflow description (workflow.rst: what was run and the
# headline tables) with these entries below it, instead of on the rule graph. Keep the values
# numbers or lists: Snakemake 9.27 shows a text value as docutils' internal parts, not as text.
"The rule graph and run times: Workflow and Statistics in the menu": []
