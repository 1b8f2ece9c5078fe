// ViSP 3.5's photometric feature (Debian's libvisp-visual-features-dev), as its example
// photometricVisualServoing.cpp uses it: vpFeatureLuminance built on the desired and the current
// image, the interaction matrix at the desired image, and the Levenberg-Marquardt step
//   v = −λ (H + μ diag(H))⁻¹ Lsdᵀ e,  H = Lsdᵀ Lsd,  e = s − s*.
// A reference we did not write, for tests/visp_luminance.rs.
//
//   visp-luminance DESIRED.pgm CURRENT.pgm px py u0 v0 Z lambda mu OUT
//
// OUT (little-endian f64): n, then Lsd row by row (n × 6), e (n), H (6 × 6), Lsdᵀ e (6), v (6);
// then the same normal equations at the current image, Ls ᵀLs (36) and Lsᵀe (6), and at the
// mean of the two matrices (Ls + Lsd) / 2, which is the mean image's at a constant depth (the
// rows are linear in the gradient): its LᵀL (36) and Lᵀe (6).
#include <visp3/core/vpCameraParameters.h>
#include <visp3/core/vpColVector.h>
#include <visp3/core/vpImage.h>
#include <visp3/core/vpMatrix.h>
#include <visp3/visual_features/vpFeatureLuminance.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <string>
#include <vector>

// A binary PGM (P5, maxval 255), comments allowed in the header.
static bool read_pgm(const char *path, vpImage<unsigned char> &img) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return false;
  std::string magic;
  f >> magic;
  if (magic != "P5") return false;
  int vals[3];
  for (int k = 0; k < 3; k++) {
    f >> std::ws;
    while (f.peek() == '#') {
      std::string line;
      std::getline(f, line);
      f >> std::ws;
    }
    f >> vals[k];
  }
  if (vals[2] != 255) return false;
  f.get();
  img.resize((unsigned)vals[1], (unsigned)vals[0]);
  f.read(reinterpret_cast<char *>(img.bitmap), (std::streamsize)vals[0] * vals[1]);
  return (bool)f;
}

int main(int argc, char **argv) {
  if (argc != 11) {
    std::cerr << "usage: visp-luminance DESIRED.pgm CURRENT.pgm px py u0 v0 Z lambda mu OUT\n";
    return 2;
  }
  vpImage<unsigned char> Id, I;
  if (!read_pgm(argv[1], Id) || !read_pgm(argv[2], I)) {
    std::cerr << "visp-luminance: cannot read the images\n";
    return 2;
  }
  double px = atof(argv[3]), py = atof(argv[4]), u0 = atof(argv[5]), v0 = atof(argv[6]);
  double Z = atof(argv[7]), lambda = atof(argv[8]), mu = atof(argv[9]);
  vpCameraParameters cam(px, py, u0, v0);

  vpFeatureLuminance sId, sI;
  sId.init(Id.getHeight(), Id.getWidth(), Z);
  sId.setCameraParameters(cam);
  sId.buildFrom(Id);
  sI.init(I.getHeight(), I.getWidth(), Z);
  sI.setCameraParameters(cam);
  sI.buildFrom(I);

  vpMatrix Lsd;
  sId.interaction(Lsd);
  vpColVector e;
  sI.error(sId, e);
  vpMatrix H = Lsd.AtA();
  vpMatrix diagH(6, 6);
  diagH.eye(6);
  for (unsigned i = 0; i < 6; i++) diagH[i][i] = H[i][i];
  vpColVector g = Lsd.t() * e;
  vpColVector v = -lambda * (((mu * diagH) + H).inverseByLU() * g);

  vpMatrix Ls;
  sI.interaction(Ls);
  vpMatrix Lm = (Ls + Lsd) * 0.5;

  std::vector<double> out;
  unsigned n = Lsd.getRows();
  out.push_back(n);
  for (unsigned r = 0; r < n; r++)
    for (unsigned c = 0; c < 6; c++) out.push_back(Lsd[r][c]);
  for (unsigned r = 0; r < n; r++) out.push_back(e[r]);
  for (unsigned r = 0; r < 6; r++)
    for (unsigned c = 0; c < 6; c++) out.push_back(H[r][c]);
  for (unsigned r = 0; r < 6; r++) out.push_back(g[r]);
  for (unsigned r = 0; r < 6; r++) out.push_back(v[r]);
  for (const vpMatrix *L : {&Ls, &Lm}) {
    vpMatrix LtL = L->AtA();
    vpColVector Lte = L->t() * e;
    for (unsigned r = 0; r < 6; r++)
      for (unsigned c = 0; c < 6; c++) out.push_back(LtL[r][c]);
    for (unsigned r = 0; r < 6; r++) out.push_back(Lte[r]);
  }
  FILE *f = fopen(argv[10], "wb");
  if (!f || fwrite(out.data(), sizeof(double), out.size(), f) != out.size()) {
    std::cerr << "visp-luminance: cannot write " << argv[10] << "\n";
    return 2;
  }
  fclose(f);
  return 0;
}
