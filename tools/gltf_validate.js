// node tools/gltf_validate.js FILE...: the Khronos glTF-Validator's report of each file, one JSON line each
const validator = require('gltf-validator');
const fs = require('fs');
(async () => {
  for (const f of process.argv.slice(2)) {
    const r = await validator.validateBytes(new Uint8Array(fs.readFileSync(f)));
    console.log(JSON.stringify({file: f, errors: r.issues.numErrors, warnings: r.issues.numWarnings,
      infos: r.issues.numInfos, messages: r.issues.messages.slice(0, 20)}));
  }
})().catch(e => { console.error(e); process.exit(1); });
