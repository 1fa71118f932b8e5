# Ground truth + matches -> metrics per (dataset, reference, query, method), then the tables and
# figures (vprscale.eval), all marked for the HTML report (snakemake --report results/report.html).
# One table per dataset, then auc.csv merges every dataset table in results/tables/ (also those of
# runs with other configs), so that runs of different configs add up.


def pair_records(wildcards):
    """The records of a pair's PR figure (vprscale.plan.FIGURE_ROWS of every model)."""
    return PLAN.figure_records(wildcards.dataset, wildcards.reference, wildcards.query)


rule evaluate_all:
    input:
        PLAN.evaluation_targets(),


rule tables:
    input:
        PLAN.table_targets(),


rule figures:
    input:
        PLAN.figure_targets(),


rule evaluate:
    input:
        matches="results/matches/{dataset}/{reference}/{query}/{method}.npz",
        ground_truth="results/groundtruth/{dataset}/{reference}/{query}.npz",
    output:
        "results/evaluation/{dataset}/{reference}/{query}/{method}.json",
    log:
        "results/logs/evaluate/{dataset}/{reference}/{query}/{method}.log",
    resources:
        mem_mb=job_mem_mb("evaluate"),
    params:
        conf=stage_conf("evaluate"),
    run:
        run_stage(
            "vprscale.eval.evaluate.evaluate", input, output, params, log, threads
        )


# cnn matches: the same evaluation, one job per (pair, model) over its rows (layer x encoder),
# with the model's network, layer, encoder and weights labels.
for group, (rows, models) in PLAN.cnn_groups().items():

    rule:
        name:
            f"evaluate_cnn_{group}"
        input:
            matches=[
                f"results/matches/{{dataset}}/{{reference}}/{{query}}/cnn/{{model}}/{layer}/{encoder}.npz"
                for layer, encoder in rows
            ],
            ground_truth="results/groundtruth/{dataset}/{reference}/{query}.npz",
        output:
            [
                f"results/evaluation/{{dataset}}/{{reference}}/{{query}}/cnn/{{model}}/{layer}/{encoder}.json"
                for layer, encoder in rows
            ],
        log:
            "results/logs/evaluate/{dataset}/{reference}/{query}/cnn/{model}.log",
        wildcard_constraints:
            model=alternatives(models),
        resources:
            mem_mb=job_mem_mb("evaluate_cnn"),
        params:
            conf=stage_conf("evaluate_cnn"),
        run:
            run_stage(
                "vprscale.eval.evaluate.evaluate_cnn",
                input,
                output,
                params,
                log,
                threads,
            )


# sequence-matched cnn rows (method cnn+seq): one evaluation per match file.
rule evaluate_sequence:
    input:
        matches="results/matches/{dataset}/{reference}/{query}/cnn+seq/{model}/{layer}/{encoder}.npz",
        ground_truth="results/groundtruth/{dataset}/{reference}/{query}.npz",
    output:
        "results/evaluation/{dataset}/{reference}/{query}/cnn+seq/{model}/{layer}/{encoder}.json",
    log:
        "results/logs/evaluate/{dataset}/{reference}/{query}/cnn+seq/{model}/{layer}/{encoder}.log",
    resources:
        mem_mb=job_mem_mb("evaluate_sequence"),
    params:
        conf=stage_conf("evaluate_sequence"),
    run:
        run_stage(
            "vprscale.eval.evaluate.evaluate_sequence",
            input,
            output,
            params,
            log,
            threads,
        )


rule dataset_table:
    input:
        records=lambda w: PLAN.dataset_records(w.dataset),
    output:
        table=report(
            "results/tables/{dataset}.csv",
            caption="../report/dataset_table.rst",
            category="Tables · {dataset}",
            subcategory="1 AUC table, every row",
            labels={"dataset": "{dataset}", "format": "CSV"},
        ),
        markdown=report(
            "results/tables/{dataset}.md",
            caption="../report/dataset_table.rst",
            category="Tables · {dataset}",
            subcategory="1 AUC table, every row",
            labels={"dataset": "{dataset}", "format": "Markdown"},
        ),
        html=report(
            "results/tables/{dataset}.html",
            caption="../report/dataset_table.rst",
            category="Tables · {dataset}",
            subcategory="1 AUC table, every row",
            labels={"dataset": "{dataset}", "format": "HTML"},
        ),
    log:
        "results/logs/dataset_table/{dataset}.log",
    params:
        conf=stage_conf("dataset_table"),
    run:
        run_stage(
            "vprscale.eval.tables.dataset_table",
            input,
            output,
            params,
            log,
            threads,
        )


rule auc_table:
    input:
        tables=PLAN.merged_tables(),
    output:
        report(
            "results/tables/auc.csv",
            caption="../report/auc.rst",
            category="Tables · all datasets",
            subcategory="auc.csv",
            labels={"dataset": "all", "format": "CSV"},
        ),
    log:
        "results/logs/auc_table.log",
    params:
        conf=stage_conf("auc_table"),
    run:
        run_stage("vprscale.eval.tables.auc_table", input, output, params, log, threads)


# The encoders side by side on each network's last conv layer (the paper's Figure 5).
rule encoder_table:
    input:
        table="results/tables/{dataset}.csv",
    output:
        table="results/tables/encoders/{dataset}.csv",
        markdown=report(
            "results/tables/encoders/{dataset}.md",
            caption="../report/encoders.rst",
            category="Tables · {dataset}",
            subcategory="3 encoders (Figure 5)",
            labels={"dataset": "{dataset}", "format": "Markdown"},
        ),
        figure=report(
            "results/figures/{dataset}/encoders.png",
            caption="../report/encoders.rst",
            category="Figures · {dataset}",
            subcategory="3 encoders (Figure 5)",
            labels={"dataset": "{dataset}", "format": "figure"},
        ),
    log:
        "results/logs/encoder_table/{dataset}.log",
    params:
        conf=stage_conf("encoder_table"),
    run:
        run_stage(
            "vprscale.eval.tables.encoder_table",
            input,
            output,
            params,
            log,
            threads,
        )


rule pr_figure:
    input:
        records=pair_records,
    output:
        report(
            "results/figures/{dataset}/{reference}/{query}/pr.png",
            caption="../report/pr.rst",
            category="Figures · {dataset}",
            subcategory="4 precision-recall",
            labels={
                "dataset": "{dataset}",
                "reference": "{reference}",
                "query": "{query}",
            },
        ),
    log:
        "results/logs/pr_figure/{dataset}/{reference}/{query}.log",
    params:
        conf=stage_conf("pr_figure"),
    run:
        run_stage(
            "vprscale.eval.figures.pr_figure", input, output, params, log, threads
        )


rule layer_figure:
    input:
        table="results/tables/{dataset}.csv",
    output:
        png=report(
            "results/figures/{dataset}/layers.png",
            caption="../report/layers.rst",
            category="Figures · {dataset}",
            subcategory="2 per-layer AUC (Figures 7-10)",
            labels={"dataset": "{dataset}", "format": "PNG"},
        ),
        svg="results/figures/{dataset}/layers.svg",
    log:
        "results/logs/layer_figure/{dataset}.log",
    params:
        conf=stage_conf("layer_figure"),
    run:
        run_stage(
            "vprscale.eval.layers.layer_figure", input, output, params, log, threads
        )


rule pivot_table:
    input:
        table="results/tables/{dataset}.csv",
    output:
        markdown=report(
            "results/tables/layers/{dataset}.md",
            caption="../report/pivot.rst",
            category="Tables · {dataset}",
            subcategory="2 per-layer AUC, layers x networks",
            labels={"dataset": "{dataset}", "format": "Markdown"},
        ),
        html=report(
            "results/tables/layers/{dataset}.html",
            caption="../report/pivot.rst",
            category="Tables · {dataset}",
            subcategory="2 per-layer AUC, layers x networks",
            labels={"dataset": "{dataset}", "format": "HTML"},
        ),
    log:
        "results/logs/pivot_table/{dataset}.log",
    params:
        conf=stage_conf("pivot_table"),
    run:
        run_stage(
            "vprscale.eval.pivot.pivot_table", input, output, params, log, threads
        )


rule summary:
    input:
        table="results/tables/{dataset}.csv",
    output:
        figure=report(
            "results/figures/{dataset}/summary.png",
            caption="../report/summary.rst",
            category="Figures · {dataset}",
            subcategory="1 summary, best of each family",
            labels={"dataset": "{dataset}", "format": "figure"},
        ),
        markdown=report(
            "results/tables/summary/{dataset}.md",
            caption="../report/summary.rst",
            category="Tables · {dataset}",
            subcategory="4 summary, best of each family",
            labels={"dataset": "{dataset}", "format": "Markdown"},
        ),
    log:
        "results/logs/summary/{dataset}.log",
    params:
        conf=stage_conf("summary"),
    run:
        run_stage("vprscale.eval.summary.summary", input, output, params, log, threads)


rule similarity_figure:
    input:
        unpack(lambda w: PLAN.similarity_inputs(w.dataset, w.reference, w.query)),
    output:
        report(
            "results/figures/{dataset}/{reference}/{query}/similarity.png",
            caption="../report/similarity.rst",
            category="Figures · {dataset}",
            subcategory="5 similarity matrices",
            labels={
                "dataset": "{dataset}",
                "reference": "{reference}",
                "query": "{query}",
            },
        ),
    log:
        "results/logs/similarity_figure/{dataset}/{reference}/{query}.log",
    resources:
        mem_mb=job_mem_mb("similarity_figure"),
    params:
        conf=stage_conf("similarity_figure"),
    run:
        run_stage(
            "vprscale.eval.similarity.similarity_figure",
            input,
            output,
            params,
            log,
            threads,
        )


rule network_figure:
    input:
        unpack(lambda w: PLAN.network_figure_inputs(w.model)),
    output:
        filters=report(
            "results/figures/models/{model}/filters.png",
            caption="../report/internals.rst",
            category="Networks · filters, patches, training",
            subcategory="{model}",
            labels={"model": "{model}", "figure": "conv1 filters"},
        ),
        patches=report(
            "results/figures/models/{model}/patches.png",
            caption="../report/internals.rst",
            category="Networks · filters, patches, training",
            subcategory="{model}",
            labels={"model": "{model}", "figure": "top patches"},
        ),
    log:
        "results/logs/network_figure/{model}.log",
    threads: 2
    resources:
        mem_mb=job_mem_mb("network_figure"),
    params:
        conf=stage_conf("network_figure"),
    run:
        run_stage(
            "vprscale.eval.internals.network_figure",
            input,
            output,
            params,
            log,
            threads,
        )


rule heatmap_figure:
    input:
        unpack(lambda w: PLAN.heatmap_inputs(w.dataset, w.reference, w.query)),
    output:
        report(
            "results/figures/{dataset}/{reference}/{query}/heatmaps.png",
            caption="../report/heatmaps.rst",
            category="Figures · {dataset}",
            subcategory="6 feature heat maps (Figure 1b)",
            labels={
                "dataset": "{dataset}",
                "reference": "{reference}",
                "query": "{query}",
            },
        ),
    log:
        "results/logs/heatmap_figure/{dataset}/{reference}/{query}.log",
    threads: 2
    resources:
        mem_mb=job_mem_mb("heatmap_figure"),
    params:
        conf=stage_conf("heatmap_figure"),
    run:
        run_stage(
            "vprscale.eval.heatmaps.heatmap_figure",
            input,
            output,
            params,
            log,
            threads,
        )
