# The cnn method (vprscale.match.cnn): a layer's flattened activations (encoder none) or an
# encoder's descriptors compared across a pair; and sequence matching over a cnn row's
# similarity matrix (vprscale.match.sequence): method cnn+seq.


def cnn_match_inputs(wildcards):
    """query_<encoder> and reference_<encoder> files of every encoder of the model's rows."""
    w = wildcards
    inputs = {}
    for encoder in dict.fromkeys(e for _, e in PLAN.model_rows[w.model]):
        for side, traverse in (("query", w.query), ("reference", w.reference)):
            inputs[f"{side}_{encoder}"] = PLAN.descriptor_file(
                w.dataset, traverse, w.model, encoder, w.reference
            )
    return inputs


# One job per (pair, model) matches all its cnn rows (one match file per layer x encoder), so
# that the many small matches cost one Python start each pair and model; models with the same
# rows share a rule (e.g. match_cnn_amosnet_hybridnet and match_cnn_caffenet).
for group, (rows, models) in PLAN.cnn_groups().items():

    rule:
        name:
            f"match_cnn_{group}"
        input:
            unpack(cnn_match_inputs),
        output:
            [
                f"results/matches/{{dataset}}/{{reference}}/{{query}}/cnn/{{model}}/{layer}/{encoder}.npz"
                for layer, encoder in rows
            ],
        log:
            "results/logs/match_cnn/{dataset}/{reference}/{query}/{model}.log",
        wildcard_constraints:
            model=alternatives(models),
        threads: 2
        resources:
            mem_mb=job_mem_mb("match_cnn"),
        params:
            conf=stage_conf("match_cnn"),
        run:
            run_stage(
                "vprscale.match.cnn.match_cnn", input, output, params, log, threads
            )


rule match_sequence:
    input:
        matches="results/matches/{dataset}/{reference}/{query}/cnn/{model}/{layer}/{encoder}.npz",
    output:
        "results/matches/{dataset}/{reference}/{query}/cnn+seq/{model}/{layer}/{encoder}.npz",
    log:
        "results/logs/match_sequence/{dataset}/{reference}/{query}/{model}/{layer}/{encoder}.log",
    threads: 2
    resources:
        mem_mb=job_mem_mb("match_sequence"),
    params:
        conf=stage_conf("match_sequence"),
    run:
        run_stage(
            "vprscale.match.sequence.match_sequence",
            input,
            output,
            params,
            log,
            threads,
        )
