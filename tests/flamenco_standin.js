// A stand-in of Flamenco 3's documented job-compiler API (author.Task, author.Command, task.addCommand,
// job.addTask, job.settings with JOB_TYPE's defaults), enough to run a job type's compileJob under Node.
// Usage: node flamenco_standin.js JOB_TYPE.js SETTINGS.json  -> the compiled tasks as JSON on stdout.
const fs = require("fs");
const vm = require("vm");

const [script, settingsPath] = process.argv.slice(2);
const author = {
  Task(name, type) {
    const task = { name, type, commands: [], dependencies: [] };
    task.addCommand = (cmd) => task.commands.push(cmd);
    task.addDependency = (other) => task.dependencies.push(other.name);
    return task;
  },
  Command(type, parameters) {
    return { type, parameters };
  },
};
const context = vm.createContext({ author, console });
vm.runInContext(fs.readFileSync(script, "utf8") + "\n;this.JOB_TYPE = JOB_TYPE; this.compileJob = compileJob;", context);
const given = JSON.parse(fs.readFileSync(settingsPath, "utf8"));
const settings = {};
for (const def of context.JOB_TYPE.settings) {
  if (def.key in given) settings[def.key] = given[def.key];
  else if ("default" in def) settings[def.key] = def.default;
  else if (def.required) throw `missing required setting ${def.key}`;
}
const tasks = [];
const job = { settings, addTask: (t) => tasks.push(t) };
try {
  context.compileJob(job);
} catch (err) {
  process.stderr.write(String(err) + "\n");
  process.exit(1);
}
process.stdout.write(JSON.stringify({ label: context.JOB_TYPE.label, tasks }));
