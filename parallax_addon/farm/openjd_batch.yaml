# Open Job Description (Deadline Cloud, `openjd run`): the parallax batch split into Shards tasks, each
# `batch --shard K/N` over every .blend in InputDir. Workers must see InputDir and OutDir at the same
# paths (shared storage); each shard writes OutDir/report-K-of-N.json. Check: openjd check openjd_batch.yaml
specificationVersion: jobtemplate-2023-09
name: Parallax batch {{Param.Shards}} shards
parameterDefinitions:
  - name: InputDir
    type: PATH
    objectType: DIRECTORY
    dataFlow: IN
    description: folder of the .blend files (each one is an input)
  - name: OutDir
    type: PATH
    objectType: DIRECTORY
    dataFlow: OUT
    description: the batch's --out (outputs are never overwritten without --force in ExtraArgs)
  - name: Shards
    type: INT
    default: 4
    minValue: 1
    maxValue: 1000
  - name: Frames
    type: STRING
    default: ""
    description: "A..B to render those frames (--render --frames A..B); empty: apply and save only"
  - name: BatchCommand
    type: STRING
    default: "python -m parallax_addon batch"
    description: "how a worker runs the batch; with a Blender binary: blender -b --factory-startup -P ADDON/parallax_addon/tools/batch_script.py --"
  - name: AddonPath
    type: STRING
    default: ""
    description: "folder holding parallax_addon/ for PYTHONPATH (empty: installed already)"
  - name: ExtraArgs
    type: STRING
    default: ""
    description: "more batch options, e.g. --method secant --device CUDA"
steps:
  - name: Batch
    parameterSpace:
      taskParameterDefinitions:
        - name: Shard
          type: INT
          range: "1-{{Param.Shards}}"
    script:
      actions:
        onRun:
          command: bash
          args: ["{{Task.File.Run}}"]
      embeddedFiles:
        - name: Run
          type: TEXT
          data: |
            set -euo pipefail
            shopt -s nullglob
            inputs=("{{Param.InputDir}}"/*.blend)
            if [ ${#inputs[@]} -eq 0 ]; then echo "no .blend file in {{Param.InputDir}}" >&2; exit 2; fi
            render=()
            if [ -n "{{Param.Frames}}" ]; then render=(--render --frames "{{Param.Frames}}"); fi
            if [ -n "{{Param.AddonPath}}" ]; then export PYTHONPATH="{{Param.AddonPath}}${PYTHONPATH:+:$PYTHONPATH}"; fi
            # word-split on purpose: the command and the extra options are lists of words
            exec {{Param.BatchCommand}} "${inputs[@]}" --out "{{Param.OutDir}}" \
              --shard "{{Task.Param.Shard}}/{{Param.Shards}}" "${render[@]}" {{Param.ExtraArgs}}
