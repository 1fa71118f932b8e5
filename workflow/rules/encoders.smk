# Encoders (vprscale.encoders): cached layer activations -> one descriptor per image, per
# (dataset, traverse, model, encoder). One rule per configured encoder, encode_<name>, plus
# fit_<name> for an encoder that is fitted (e.g. crosslayer's PCA), on the pair's reference
# traverse only; a fitted encoder's descriptors are per reference ({reference}.h5).


def encoder_inputs(name):
    """The inputs of encode_<name>: the features, the fitted state (fitted encoders: the one
    fitted on the pair's reference) and the plugin file, if any (a tracked input)."""
    spec = PLAN.encoders[name]

    def inputs(wildcards):
        w = wildcards
        files = {"features": f"results/features/{w.dataset}/{w.traverse}/{w.model}.h5"}
        if spec.fitted:
            files["state"] = (
                f"results/encoders/{w.dataset}/{w.reference}/{w.model}/{name}.npz"
            )
        return {**files, "plugin": [spec.plugin] if spec.plugin else []}

    return inputs


rule encode_all:
    input:
        PLAN.descriptor_targets(),


for name, spec in PLAN.encoders.items():
    # a fitted encoder's descriptors and logs are per reference traverse
    descriptors = f"{name}/{{reference}}.h5" if spec.fitted else f"{name}.h5"
    logs = f"{{model}}/{{reference}}.log" if spec.fitted else "{model}.log"
    if spec.fitted:

        rule:
            name:
                f"fit_{name}"
            input:
                features="results/features/{dataset}/{reference}/{model}.h5",
                plugin=[spec.plugin] if spec.plugin else [],
            output:
                f"results/encoders/{{dataset}}/{{reference}}/{{model}}/{name}.npz",
            log:
                f"results/logs/fit_{name}/{{dataset}}/{{reference}}/{{model}}.log",
            benchmark:
                f"results/benchmarks/fit_{name}/{{dataset}}/{{reference}}/{{model}}.tsv"
            wildcard_constraints:
                model=alternatives(spec.models),
            threads: 2
            resources:
                mem_mb=job_mem_mb("fit_encoder", encoder=name),
            params:
                conf=stage_conf("fit_encoder", encoder=name),
            run:
                run_stage(
                    "vprscale.encoders.encode.fit_encoder",
                    input,
                    output,
                    params,
                    log,
                    threads,
                )

    rule:
        name:
            f"encode_{name}"
        input:
            unpack(encoder_inputs(name)),
        output:
            f"results/descriptors/{{dataset}}/{{traverse}}/{{model}}/{descriptors}",
        log:
            f"results/logs/encode_{name}/{{dataset}}/{{traverse}}/{logs}",
        wildcard_constraints:
            model=alternatives(spec.models),
        threads: 1
        resources:
            mem_mb=job_mem_mb("encode", encoder=name),
        params:
            conf=stage_conf("encode", encoder=name),
        run:
            run_stage(
                "vprscale.encoders.encode.encode",
                input,
                output,
                params,
                log,
                threads,
            )
