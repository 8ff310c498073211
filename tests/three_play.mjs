// Play a rigged GLB's first animation with three.js and print the skinned vertices at given times.
//
// Runs with rigcheck's three.js (installed by its check.sh); tests/test_motion.py calls it:
//
//     node three_play.mjs RIGCHECK_HOME MODEL.glb T1,T2,...
//
// Prints JSON: for each time, the vertices of every SkinnedMesh in the file's order, after
// AnimationMixer.setTime and three's own CPU skinning (SkinnedMesh.getVertexPosition).
import fs from 'node:fs';
import { pathToFileURL } from 'node:url';

if (typeof globalThis.self === 'undefined') globalThis.self = globalThis;
const [home, file, times] = process.argv.slice(2);
const modules = `${home}/node_modules/three`;
const THREE = await import(pathToFileURL(`${modules}/build/three.module.js`).href);
const { GLTFLoader } = await import(pathToFileURL(`${modules}/examples/jsm/loaders/GLTFLoader.js`).href);

const buffer = fs.readFileSync(file);
const loader = new GLTFLoader();
// no image decoding in Node, and skinning does not need the textures
loader.register(() => ({ name: 'stub_textures', loadTexture: () => Promise.resolve(new THREE.Texture()) }));
const gltf = await loader.parseAsync(buffer.buffer.slice(buffer.byteOffset, buffer.byteOffset + buffer.length), '');
const mixer = new THREE.AnimationMixer(gltf.scene);
mixer.clipAction(gltf.animations[0]).play();
const meshes = [];
gltf.scene.traverse((object) => { if (object.isSkinnedMesh) meshes.push(object); });

const frames = [];
for (const time of times.split(',').map(Number)) {
  mixer.setTime(time);
  gltf.scene.updateMatrixWorld(true);
  const vertices = [];
  const vertex = new THREE.Vector3();
  for (const mesh of meshes) {
    mesh.skeleton.update();
    for (let i = 0; i < mesh.geometry.attributes.position.count; i++) {
      mesh.getVertexPosition(i, vertex);  // skinned
      vertex.applyMatrix4(mesh.matrixWorld);
      vertices.push([vertex.x, vertex.y, vertex.z]);
    }
  }
  frames.push(vertices);
}
console.log(JSON.stringify({ clip: gltf.animations[0].name, duration: gltf.animations[0].duration, frames }));
