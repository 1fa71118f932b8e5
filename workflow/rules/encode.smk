# Encoders (vprscale.encoders.encode): cached layer activations -> one descriptor per image, per (dataset,
# traverse, model, encoder). One rule per configured encoder (encode_<name>), plus fit_<name> for
# an encoder that is fitted (e.g. crosslayer's PCA), on the pair's reference traverse only.
for name, spec in ENCODER_SPECS.items():
    if spec.fitted:

        rule:
            name:
                f"fit_{name}"
            input:
                features="results/features/{dataset}/{reference}/{model}.h5",
                plugin=plugin_input(name),
            output:
                f"results/encoders/{{dataset}}/{{reference}}/{{model}}/{name}.npz",
            log:
                f"results/logs/fit_{name}/{{dataset}}/{{reference}}/{{model}}.log",
            benchmark:
                f"results/benchmarks/fit_{name}/{{dataset}}/{{reference}}/{{model}}.tsv"
            wildcard_constraints:
                model=_alternatives(spec.models),
            threads: 2
            params:
                encoder=name,
                spec=encoder_params(name),
            script:
                "../scripts/fit_encoder.py"

        rule:
            name:
                f"encode_{name}"
            input:
                features="results/features/{dataset}/{traverse}/{model}.h5",
                state=f"results/encoders/{{dataset}}/{{reference}}/{{model}}/{name}.npz",
                plugin=plugin_input(name),
            output:
                f"results/descriptors/{{dataset}}/{{traverse}}/{{model}}/{name}/{{reference}}.h5",
            log:
                f"results/logs/encode_{name}/{{dataset}}/{{traverse}}/{{model}}/{{reference}}.log",
            wildcard_constraints:
                model=_alternatives(spec.models),
            threads: 1
            params:
                encoder=name,
                spec=encoder_params(name),
            script:
                "../scripts/encode.py"

    else:

        rule:
            name:
                f"encode_{name}"
            input:
                features="results/features/{dataset}/{traverse}/{model}.h5",
                plugin=plugin_input(name),
            output:
                f"results/descriptors/{{dataset}}/{{traverse}}/{{model}}/{name}.h5",
            log:
                f"results/logs/encode_{name}/{{dataset}}/{{traverse}}/{{model}}.log",
            wildcard_constraints:
                model=_alternatives(spec.models),
            threads: 1
            params:
                encoder=name,
                spec=encoder_params(name),
            script:
                "../scripts/encode.py"


# Sequence matching over a cnn row's similarity matrix (vprscale.match.sequence): method cnn+seq.
rule match_sequence:
    input:
        "results/matches/{dataset}/{reference}/{query}/cnn/{model}/{layer}/{encoder}.npz",
    output:
        "results/matches/{dataset}/{reference}/{query}/cnn+seq/{model}/{layer}/{encoder}.npz",
    log:
        "results/logs/match_sequence/{dataset}/{reference}/{query}/{model}/{layer}/{encoder}.log",
    threads: 2
    params:
        conf=sequence_params,
    script:
        "../scripts/match_sequence.py"
