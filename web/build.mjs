// Bundles the dashboard into ../static (committed, so that the server runs without node).
import { build } from "esbuild";
import { copyFileSync } from "node:fs";

await build({
  entryPoints: ["src/main.ts"],
  bundle: true,
  format: "esm",
  target: "es2022",
  minify: true,
  sourcemap: false,
  legalComments: "none",
  outfile: "../static/app.js",
  logLevel: "warning",
});
copyFileSync("node_modules/uplot/dist/uPlot.min.css", "../static/uplot.css");
