// Reads a glTF file under node with the npm packages that tests/test_export.py
// needs, in the folder named by CCM_NPM_PREFIX (`npm install --prefix DIR
// gltf-validator three`, as .ci/run does):
//
//   node tests/gltf_node.mjs validate FILE   the Khronos glTF-Validator's report
//   node tests/gltf_node.mjs evaluate FILE   three.js's playback of the file
//
// `evaluate` loads the file with three.js's GLTFLoader (parse of an
// ArrayBuffer: no DOM needed), plays its first animation with an
// AnimationMixer at each key time of the clip (the frames ccm exported) and
// reads every vertex of every SkinnedMesh back through getVertexPosition,
// which applies the morph targets at their current influences, then the bone
// transforms (applyBoneTransform). It prints one JSON object on stdout:
// {"times": [...], "meshes": [{"name", "count"}], "positions": [frame][vertex][x, y, z]},
// vertices of the meshes in scene order (a mesh's primitives in file order).
import fs from "node:fs";
import path from "node:path";
import { createRequire } from "node:module";
import { fileURLToPath, pathToFileURL } from "node:url";

const prefix = process.env.CCM_NPM_PREFIX;
if (!prefix) {
  console.error("CCM_NPM_PREFIX is not set (a folder with node_modules/three and gltf-validator)");
  process.exit(2);
}
const modules = path.join(path.resolve(prefix), "node_modules");
const [, , command, file] = process.argv;

async function validate() {
  const require = createRequire(path.join(modules, "noop.js"));
  const validator = require("gltf-validator");
  const data = new Uint8Array(fs.readFileSync(file));
  const report = await validator.validateBytes(data, {
    uri: path.basename(file),
    maxIssues: 1000,
    externalResourceFunction: (uri) =>
      Promise.resolve(
        new Uint8Array(fs.readFileSync(path.resolve(path.dirname(file), decodeURIComponent(uri)))),
      ),
  });
  console.log(
    JSON.stringify({
      validator: report.validatorVersion,
      numErrors: report.issues.numErrors,
      numWarnings: report.issues.numWarnings,
      numInfos: report.issues.numInfos,
      numHints: report.issues.numHints,
      messages: report.issues.messages,
    }),
  );
}

async function evaluate() {
  const threeUrl = pathToFileURL(path.join(modules, "three", "build", "three.module.js")).href;
  const loaderUrl = pathToFileURL(
    path.join(modules, "three", "examples", "jsm", "loaders", "GLTFLoader.js"),
  ).href;
  const THREE = await import(threeUrl);
  const { GLTFLoader } = await import(loaderUrl);

  // A .gltf's .bin is fetched through FileLoader, which reports progress with
  // the DOM's ProgressEvent (node 20 has Event but not it), and node's fetch
  // has no file: URLs.
  globalThis.ProgressEvent ??= class ProgressEvent extends Event {
    constructor(type, init = {}) {
      super(type);
      Object.assign(this, init);
    }
  };
  const fetchHttp = globalThis.fetch;
  globalThis.fetch = async (request) => {
    const url = typeof request === "string" ? request : request.url;
    if (!url.startsWith("file:")) return fetchHttp(request);
    return new Response(fs.readFileSync(fileURLToPath(url)), { status: 200 });
  };

  const bytes = fs.readFileSync(file);
  const data = bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength);
  const base = pathToFileURL(path.dirname(path.resolve(file)) + path.sep).href;
  const gltf = await new Promise((resolve, reject) =>
    new GLTFLoader().parse(data, base, resolve, reject),
  );
  const scene = gltf.scene;
  const meshes = [];
  scene.traverse((object) => {
    if (object.isSkinnedMesh) meshes.push(object);
  });
  if (!meshes.length) throw new Error("no SkinnedMesh in the file");

  const clip = gltf.animations[0];
  let times = [0];
  let mixer = null;
  if (clip) {
    times = Array.from(clip.tracks[0].times);
    mixer = new THREE.AnimationMixer(scene);
    const action = mixer.clipAction(clip);
    action.setLoop(THREE.LoopOnce, 1);
    action.clampWhenFinished = true;
    action.play();
  }
  const positions = [];
  const v = new THREE.Vector3();
  for (const t of times) {
    if (mixer) mixer.setTime(t);
    scene.updateMatrixWorld(true);
    const frame = [];
    for (const mesh of meshes) {
      const count = mesh.geometry.attributes.position.count;
      for (let i = 0; i < count; i++) {
        mesh.getVertexPosition(i, v);
        frame.push([v.x, v.y, v.z]);
      }
    }
    positions.push(frame);
  }
  console.log(
    JSON.stringify({
      three: THREE.REVISION,
      times,
      meshes: meshes.map((m) => ({
        name: m.name,
        count: m.geometry.attributes.position.count,
        morphTargets: (m.morphTargetInfluences || []).length,
      })),
      positions,
    }),
  );
}

const commands = { validate, evaluate };
if (!commands[command] || !file) {
  console.error("usage: node gltf_node.mjs validate|evaluate FILE");
  process.exit(2);
}
commands[command]().catch((error) => {
  console.error(String(error && error.stack ? error.stack : error));
  process.exit(1);
});
