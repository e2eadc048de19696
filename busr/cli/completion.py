"""``busr completion SHELL``: the tab-completion script of ``busr`` (argcomplete) for a shell."""

from __future__ import annotations

import argparse

SHELLS = ("bash", "zsh", "fish", "tcsh", "powershell")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "completion",
        help="print the shell completion script",
        description="Print the tab-completion script of busr for SHELL.  Load it in the shell's "
        'start-up file, e.g. in ~/.bashrc: eval "$(busr completion bash)"; zsh: the same line in '
        "~/.zshrc; fish: busr completion fish > ~/.config/fish/completions/busr.fish.",
    )
    p.add_argument("shell", choices=SHELLS, nargs="?", default="bash", help="the shell")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    import argcomplete

    print(argcomplete.shellcode(["busr"], shell=args.shell), end="")
    return 0
