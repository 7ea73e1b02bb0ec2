// Validate one .gltf with the Khronos glTF validator (npm gltf-validator, installed by `make test`
// under .node/) and print its report as JSON. External files (the images) are read relative to the
// .gltf, so the validator checks them too. Usage: node tests/gltf_validate.js path/to/file.gltf
"use strict";
const fs = require("fs");
const path = require("path");
const validator = require(path.join(__dirname, "..", ".node", "node_modules", "gltf-validator"));

const file = path.resolve(process.argv[2]);
const readExternal = (uri) =>
  new Promise((resolve, reject) => {
    fs.readFile(path.resolve(path.dirname(file), decodeURIComponent(uri)), (err, data) =>
      err ? reject(err.toString()) : resolve(data)
    );
  });

validator
  .validateBytes(new Uint8Array(fs.readFileSync(file)), {
    uri: path.basename(file),
    format: "gltf",
    maxIssues: 0,
    writeTimestamp: false,
    externalResourceFunction: readExternal,
  })
  .then(
    (report) => console.log(JSON.stringify(report)),
    (error) => {
      console.error(String(error));
      process.exit(2);
    }
  );
