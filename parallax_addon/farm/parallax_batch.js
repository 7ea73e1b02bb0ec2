// Flamenco 3 job type: the parallax batch as one task per shard, each `batch --shard K/N` run by the
// Blender binary of the Worker ({blender}, a Flamenco variable) with the add-on's batch_script.py.
// Install: copy this file into the Manager's scripts/ folder, restart the Manager. Workers must see the
// inputs and the output folder at the same paths (Flamenco's shared storage).

const JOB_TYPE = {
  label: "Parallax Batch",
  description: "Apply parallax to .blend files (and render them), split into shards",
  settings: [
    { key: "inputs", type: "string", required: true, description: "the .blend files, separated by ';'" },
    { key: "out", type: "string", subtype: "dir_path", required: true, description: "the batch's --out" },
    { key: "shards", type: "int32", default: 4, description: "tasks, one `--shard K/N` each" },
    { key: "frames", type: "string", default: "", description: "A..B: render these frames; empty: no render" },
    {
      key: "batch_script",
      type: "string",
      required: true,
      description: "the add-on's parallax_addon/tools/batch_script.py as the Workers see it",
    },
    { key: "extra_args", type: "string", default: "", description: "more batch options, e.g. --device OPTIX" },
  ],
};

function compileJob(job) {
  const s = job.settings;
  const inputs = s.inputs.split(";").map((p) => p.trim()).filter((p) => p.length > 0);
  if (inputs.length === 0) {
    throw "Parallax Batch: give at least one .blend file in 'inputs'";
  }
  const shards = s.shards || 1;
  if (!(shards >= 1)) {
    throw "Parallax Batch: 'shards' must be 1 or more";
  }
  const extra = (s.extra_args || "").split(" ").filter((a) => a.length > 0);
  const render = s.frames ? ["--render", "--frames", s.frames] : [];
  // one pass over the shards, when the Manager compiles the job
  for (let k = 1; k <= shards; k++) {
    const task = author.Task(`batch-${k}-of-${shards}`, "blender");
    const args = ["-b", "--factory-startup", "-P", s.batch_script, "--"]
      .concat(inputs, ["--out", s.out, "--shard", `${k}/${shards}`], render, extra);
    task.addCommand(author.Command("exec", { exe: "{blender}", args: args }));
    job.addTask(task);
  }
}
