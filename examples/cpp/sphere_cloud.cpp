// A method outside Python, scored by HumanSDF Bench: the distance to the nearest observed surface
// point less 4 cm (the README's SphereCloud), in plain C++17 with no library.
//
//   python cli.py export-queries --data DIR --observation tof-1 --out queries.npz
//   g++ -O2 -std=c++17 -o sphere_cloud examples/cpp/sphere_cloud.cpp
//   ./sphere_cloud queries.npz pred.npy
//   python cli.py evaluate --predictions pred.npy --queries-file queries.npz --method sphere-cloud-cpp
//     --inputs surface_points --data DIR --out sphere-cloud-cpp.json      (one line)
//
// queries.npz is an uncompressed zip of .npy files (benchmark/offline.py lists them); this reads
// query_points (F, q, 3) and surface_points (F, S, 3), float32 metres, and writes pred.npy, the
// (F, q) float32 signed distances in the same order.
#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <iostream>
#include <map>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

struct Array {
  std::vector<size_t> shape;
  std::vector<float> data;
};

static uint32_t le32(const std::string& b, size_t at) {
  return uint32_t(uint8_t(b[at])) | uint32_t(uint8_t(b[at + 1])) << 8 | uint32_t(uint8_t(b[at + 2])) << 16 |
         uint32_t(uint8_t(b[at + 3])) << 24;
}
static uint16_t le16(const std::string& b, size_t at) { return uint16_t(uint8_t(b[at])) | uint16_t(uint8_t(b[at + 1])) << 8; }

// One .npy member: float32 little-endian, C order.
static Array parse_npy(const std::string& b) {
  if (b.compare(0, 6, "\x93NUMPY") != 0) throw std::runtime_error("not a .npy member");
  size_t len = b[6] == 1 ? le16(b, 8) : le32(b, 8), start = b[6] == 1 ? 10 : 12;
  std::string header = b.substr(start, len);
  if (header.find("'<f4'") == std::string::npos || header.find("'fortran_order': False") == std::string::npos)
    throw std::runtime_error("expected a C-order float32 array, got " + header);
  Array a;
  std::string dims = header.substr(header.find('(') + 1, header.find(')') - header.find('(') - 1);
  std::stringstream ss(dims);
  for (std::string d; std::getline(ss, d, ',');)
    if (d.find_first_not_of(' ') != std::string::npos) a.shape.push_back(std::stoul(d));
  size_t n = 1;
  for (size_t d : a.shape) n *= d;
  a.data.resize(n);
  std::memcpy(a.data.data(), b.data() + start + len, n * sizeof(float));
  return a;
}

// The float32 members of an uncompressed .npz, by name (without ".npy").
static std::map<std::string, Array> read_npz(const std::string& path, const std::vector<std::string>& wanted) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot open " + path);
  std::string b((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::map<std::string, Array> out;
  for (size_t at = 0; at + 30 <= b.size() && le32(b, at) == 0x04034b50;) {   // local file headers
    if (le16(b, at + 8) != 0) throw std::runtime_error("a compressed member: expected an uncompressed .npz");
    size_t size = le32(b, at + 18), name_len = le16(b, at + 26), extra = le16(b, at + 28);
    std::string name = b.substr(at + 30, name_len);
    size_t data = at + 30 + name_len + extra;
    std::string stem = name.substr(0, name.size() - 4);
    for (const auto& w : wanted)
      if (stem == w) out[w] = parse_npy(b.substr(data, size));
    at = data + size;
  }
  for (const auto& w : wanted)
    if (!out.count(w)) throw std::runtime_error(path + " holds no " + w);
  return out;
}

static void write_npy(const std::string& path, const std::vector<size_t>& shape, const std::vector<float>& data) {
  std::string dims;
  for (size_t d : shape) dims += std::to_string(d) + ", ";
  std::string header = "{'descr': '<f4', 'fortran_order': False, 'shape': (" + dims + "), }";
  header.resize((10 + header.size() + 1 + 63) / 64 * 64 - 10, ' ');   // magic, version, length, header: 64-aligned
  header.back() = '\n';
  std::ofstream out(path, std::ios::binary);
  uint16_t len = uint16_t(header.size());
  out.write("\x93NUMPY\x01\x00", 8);
  out.put(char(len & 0xff)).put(char(len >> 8));
  out << header;
  out.write(reinterpret_cast<const char*>(data.data()), std::streamsize(data.size() * sizeof(float)));
}

int main(int argc, char** argv) {
  if (argc != 3) {
    std::cerr << "usage: sphere_cloud QUERIES.npz PRED.npy\n";
    return 2;
  }
  try {
    auto arrays = read_npz(argv[1], {"query_points", "surface_points"});
    const Array& q = arrays["query_points"];
    const Array& s = arrays["surface_points"];
    size_t frames = q.shape[0], queries = q.shape[1], points = s.shape[1];
    std::vector<float> pred(frames * queries);
    for (size_t f = 0; f < frames; ++f)
      for (size_t i = 0; i < queries; ++i) {
        const float* x = &q.data[(f * queries + i) * 3];
        float best = INFINITY;
        for (size_t j = 0; j < points; ++j) {
          const float* p = &s.data[(f * points + j) * 3];
          float dx = x[0] - p[0], dy = x[1] - p[1], dz = x[2] - p[2];
          best = std::fmin(best, dx * dx + dy * dy + dz * dz);
        }
        pred[f * queries + i] = std::sqrt(best) - 0.04f;
      }
    write_npy(argv[2], {frames, queries}, pred);
    std::cout << "wrote " << argv[2] << ": " << frames << " x " << queries << "\n";
  } catch (const std::exception& e) {
    std::cerr << "error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
