// domega IBL viewer (index.html): the split-sum shading of a `domega prefilter` bake in three.js.
//
// The specular cube is specular.ktx2 (parsed with ktx-parse: three's KTX2Loader turns an
// uncompressed cube into a 2D DataTexture), uploaded as a CompressedCubeTexture of RGBA half or
// float texels with its own mips (no PMREM, no re-filtering). Per pixel of domega's orthographic
// sphere (shading/points.py: x = -1 + (2i + 1)/W, y = 1 - (2j + 1)/H, n = (x, y, sqrt(1 - x^2 - y^2)),
// w_o = +Z; 0 off the sphere), the colour is
//   specular: textureLod(cube, r, lod) * (f0 * A + B), r = 2 (n.v) n - v, lod the mip of the
//             material's roughness in ibl.json's table (piecewise linear), (A, B) = the DFG LUT
//             (dfg.ktx2: rows roughness, columns n.v, texel centres at (j + 1/2)/S) at (n.v, roughness);
//   diffuse:  albedo / pi * E(n), E from ibl.json's sh.conventions.threejs (SphericalHarmonics3
//             radiance coefficients) by three.js's shGetIrradianceAt.
// The cube is sampled with the world direction as is: KTX/Vulkan and WebGL pick the same texel for a
// direction (CONV-KTXCUBE), and domega's world frame is three's (+Y up, camera looking down -Z).
// window.domega.readLinear() renders into a float target and returns the linear RGB, row 0 at the top.
import * as THREE from 'three';
import { read } from 'ktx-parse';

const params = new URLSearchParams(location.search);
const num = (name, fallback) => (params.has(name) ? parseFloat(params.get(name)) : fallback);
const base = params.get('bake') ?? './bake/';
const size = Math.round(num('size', 256));
const material = {
  roughness: num('roughness', 0.5), f0: num('f0', 1.0), albedo: num('albedo', 0.0),
  specular: num('specular', 1.0), diffuse: num('diffuse', 1.0), exposure: num('exposure', 0.0),
};

async function bytes(url) {
  const response = await fetch(url);
  if (!response.ok) throw new Error(`${url}: HTTP ${response.status}`);
  return new Uint8Array(await response.arrayBuffer());
}

// vkFormat 97 (R16G16B16A16_SFLOAT) or 109 (R32G32B32A32_SFLOAT): the three.js type and a typed view
function texels(container, level) {
  const copy = level.levelData.slice();  // own, aligned buffer
  if (container.vkFormat === 97) return [THREE.HalfFloatType, new Uint16Array(copy.buffer)];
  if (container.vkFormat === 109) return [THREE.FloatType, new Float32Array(copy.buffer)];
  throw new Error(`unsupported vkFormat ${container.vkFormat} (domega writes 97 or 109)`);
}

function filters(texture, type, renderer, mipmapped) {
  const linear = type === THREE.HalfFloatType || renderer.extensions.has('OES_texture_float_linear');
  texture.magFilter = linear ? THREE.LinearFilter : THREE.NearestFilter;
  texture.minFilter = linear ? (mipmapped ? THREE.LinearMipmapLinearFilter : THREE.LinearFilter)
    : (mipmapped ? THREE.NearestMipmapNearestFilter : THREE.NearestFilter);
  texture.generateMipmaps = false;
  texture.colorSpace = THREE.NoColorSpace;
  texture.needsUpdate = true;
}

function cubeTexture(container, renderer) {
  if (container.faceCount !== 6) throw new Error('specular.ktx2 is not a cube');
  const levels = container.levels.map((level) => texels(container, level));
  const type = levels[0][0];
  const faces = [];
  for (let f = 0; f < 6; f++) {
    const mipmaps = levels.map(([, data], k) => {
      const n = Math.max(1, container.pixelWidth >> k);
      return { data: data.subarray(f * n * n * 4, (f + 1) * n * n * 4), width: n, height: n };
    });
    faces.push({ mipmaps, width: container.pixelWidth, height: container.pixelHeight });
  }
  const texture = new THREE.CompressedCubeTexture(faces, THREE.RGBAFormat, type);
  filters(texture, type, renderer, levels.length > 1);
  return texture;
}

function lutTexture(container, renderer) {
  const [type, data] = texels(container, container.levels[0]);
  const texture = new THREE.DataTexture(data, container.pixelWidth, container.pixelHeight, THREE.RGBAFormat, type);
  texture.wrapS = texture.wrapT = THREE.ClampToEdgeWrapping;
  filters(texture, type, renderer, false);
  return texture;
}

// The fractional mip of a roughness: the table's roughness is increasing in the level
function lodOf(levels, roughness) {
  const r = levels.map((l) => l.roughness);
  if (roughness <= r[0]) return 0;
  for (let k = 1; k < r.length; k++) {
    if (roughness <= r[k]) return k - 1 + (roughness - r[k - 1]) / (r[k] - r[k - 1]);
  }
  return r.length - 1;
}

const vertexShader = /* glsl */ `
varying vec2 vFilm;
void main() {
  vFilm = position.xy;  // the plane spans the film [-1, 1]^2
  gl_Position = projectionMatrix * modelViewMatrix * vec4(position, 1.0);
}`;

const fragmentShader = /* glsl */ `
uniform samplerCube specularMap;
uniform sampler2D dfgLut;
uniform vec3 sh[9];
uniform float lod, roughness, specularWeight, diffuseWeight, display, exposure;
uniform vec3 f0, albedo;
varying vec2 vFilm;
const float PI = 3.141592653589793;
// three.js shGetIrradianceAt: irradiance from SphericalHarmonics3 radiance coefficients
vec3 irradianceSH(vec3 n) {
  float x = n.x, y = n.y, z = n.z;
  vec3 e = sh[0] * 0.886227;
  e += sh[1] * 2.0 * 0.511664 * y + sh[2] * 2.0 * 0.511664 * z + sh[3] * 2.0 * 0.511664 * x;
  e += sh[4] * 2.0 * 0.429043 * x * y + sh[5] * 2.0 * 0.429043 * y * z;
  e += sh[6] * (0.743125 * z * z - 0.247708) + sh[7] * 2.0 * 0.429043 * x * z;
  e += sh[8] * 0.429043 * (x * x - y * y);
  return e;
}
void main() {
  float r2 = dot(vFilm, vFilm);
  vec3 color = vec3(0.0);
  if (r2 <= 1.0) {
    vec3 n = vec3(vFilm, sqrt(1.0 - r2));
    vec3 v = vec3(0.0, 0.0, 1.0);
    float nv = n.z;
    vec3 r = 2.0 * nv * n - v;
    vec3 prefiltered = textureLod(specularMap, r, lod).rgb;
    vec2 ab = texture(dfgLut, vec2(nv, roughness)).rg;
    color = specularWeight * prefiltered * (f0 * ab.x + ab.y) + diffuseWeight * albedo / PI * irradianceSH(n);
  }
  if (display > 0.5) {  // on screen: exposure, Reinhard, sRGB
    color *= exp2(exposure);
    color = color / (1.0 + color);
    color = mix(12.92 * color, 1.055 * pow(color, vec3(1.0 / 2.4)) - 0.055, step(0.0031308, color));
  }
  gl_FragColor = vec4(color, 1.0);
}`;

async function main() {
  const canvas = document.getElementById('view');
  const renderer = new THREE.WebGLRenderer({ canvas, antialias: false });
  renderer.setPixelRatio(1);
  renderer.setSize(size, size, false);
  const [ibl, specular, lut] = await Promise.all([
    fetch(base + 'ibl.json').then((r) => { if (!r.ok) throw new Error(`${base}ibl.json: HTTP ${r.status}`); return r.json(); }),
    bytes(base + (params.get('specularFile') ?? 'specular.ktx2')), bytes(base + 'dfg.ktx2')]);
  if (!ibl.sh.conventions.threejs && material.diffuse > 0) {
    console.warn('ibl.json has no sh.conventions.threejs: the diffuse term is 0');
  }
  const shCoefficients = (ibl.sh.conventions.threejs ?? []).slice(0, 9);
  while (shCoefficients.length < 9) shCoefficients.push([0, 0, 0]);
  const levels = ibl.specular.levels;
  const uniforms = {
    specularMap: { value: cubeTexture(read(specular), renderer) },
    dfgLut: { value: lutTexture(read(lut), renderer) },
    sh: { value: shCoefficients.map((c) => new THREE.Vector3(c[0], c[1], c[2])) },
    lod: { value: lodOf(levels, material.roughness) },
    roughness: { value: material.roughness },
    f0: { value: new THREE.Vector3(material.f0, material.f0, material.f0) },
    albedo: { value: new THREE.Vector3(material.albedo, material.albedo, material.albedo) },
    specularWeight: { value: material.specular }, diffuseWeight: { value: material.diffuse },
    display: { value: 1.0 }, exposure: { value: material.exposure },
  };
  const scene = new THREE.Scene();
  scene.add(new THREE.Mesh(new THREE.PlaneGeometry(2, 2), new THREE.ShaderMaterial({ uniforms, vertexShader, fragmentShader })));
  // domega's orthographic sphere: from +Z looking at -Z, up +Y, film [-1, 1]^2
  const camera = new THREE.OrthographicCamera(-1, 1, 1, -1, 0.1, 10);
  camera.position.set(0, 0, 3);
  camera.lookAt(0, 0, 0);
  renderer.render(scene, camera);

  function readLinear() {
    const target = new THREE.WebGLRenderTarget(size, size, { type: THREE.FloatType, format: THREE.RGBAFormat,
      minFilter: THREE.NearestFilter, magFilter: THREE.NearestFilter, depthBuffer: false });
    uniforms.display.value = 0.0;
    renderer.setRenderTarget(target);
    renderer.render(scene, camera);
    const rgba = new Float32Array(size * size * 4);
    renderer.readRenderTargetPixels(target, 0, 0, size, size, rgba);
    renderer.setRenderTarget(null);
    uniforms.display.value = 1.0;
    target.dispose();
    const rgb = new Array(size * size * 3);  // row 0 at the top (readPixels gives the bottom row first)
    for (let j = 0; j < size; j++) {
      const src = (size - 1 - j) * size;
      for (let i = 0; i < size; i++) {
        for (let c = 0; c < 3; c++) rgb[(j * size + i) * 3 + c] = rgba[(src + i) * 4 + c];
      }
    }
    return rgb;
  }
  window.domega = { readLinear, lod: uniforms.lod.value, mips: levels.length, size };
  document.getElementById('status').textContent =
    `${ibl.provenance?.map ?? 'bake'}: roughness ${material.roughness}, mip ${uniforms.lod.value.toFixed(3)} of ${levels.length}`;
  window.domegaReady = true;
}

main().catch((error) => {
  window.domegaError = String(error && error.stack ? error.stack : error);
  document.getElementById('status').textContent = `error: ${error}`;
  console.error(error);
});
