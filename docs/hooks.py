"""mkdocs hook: the figures under ``results/`` go into the site as ``results/...``, and the
pages' links to ``../results/`` (right where the markdown is read in the repository) point
there."""

from pathlib import Path

from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parents[1]


def on_files(files, config):
    for png in sorted((ROOT / "results").glob("*.png")):
        files.append(
            File(
                f"results/{png.name}",
                str(ROOT),
                config["site_dir"],
                config["use_directory_urls"],
            )
        )
    return files


def on_page_markdown(markdown, page, config, files):
    return markdown.replace("](../results/", "](results/")
